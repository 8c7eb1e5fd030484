//! Checkpoints: the whole learning state of a run (agent with its RNG, step, config version,
//! the settings needed to continue) written atomically as `checkpoint.json` in the run
//! directory, and read back by `--resume`.
//!
//! Atomic means: the JSON goes into a temporary file in the same directory, which is then
//! renamed over the old checkpoint, so a kill at any moment leaves either the previous or the
//! new checkpoint, never half a file. The checkpoint is generic over the agent type so this
//! module does not depend on the learning layer; the run loop instantiates it with
//! [`nxt_core::learn::Agent`]. Key type: [`Checkpoint`].

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// The file name of the checkpoint inside a run directory.
pub const FILE_NAME: &str = "checkpoint.json";

/// Format version of `checkpoint.json`; bumped when fields change meaning.
pub const FORMAT: u32 = 1;

/// What the run loop needs to continue a run exactly where it stopped.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Checkpoint<A> {
    /// [`FORMAT`] when written.
    pub format: u32,
    /// nxt-learn version that wrote it.
    pub nxt_learn: String,
    /// Task name or path as given on the command line.
    pub task: String,
    /// The config file being watched, if any (resume watches it again).
    pub config_path: Option<PathBuf>,
    /// The text of the config version in force.
    pub config_text: String,
    /// Which config version is in force (1 = as started).
    pub config_version: u32,
    /// The `--port` selector string.
    pub port: String,
    /// The run's seed.
    pub seed: u64,
    /// Total steps the run was asked for.
    pub total_steps: u64,
    /// Steps completed (the next step to run has this index).
    pub step: u64,
    /// True when the run did all its planned steps; resume then asks for a larger `--steps`.
    pub finished: bool,
    /// False when the run was started with `--no-record`: a resume records no trace either.
    /// Absent in older checkpoints, which were recording.
    #[serde(default = "recording")]
    pub record: bool,
    /// The agent: Q, V, policy, counts, RNG state, convergence tracker.
    pub agent: A,
}

fn recording() -> bool {
    true
}

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Writing the temporary file or renaming it failed.
    #[error("cannot write checkpoint {path}: {source}")]
    Write {
        /// The checkpoint path.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The checkpoint file could not be read.
    #[error(
        "cannot read checkpoint {path}: {source} (is this a run directory? it needs {FILE_NAME})"
    )]
    Read {
        /// The checkpoint path.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a checkpoint this version understands.
    #[error("{path}: not a valid checkpoint: {message}")]
    Invalid {
        /// The checkpoint path.
        path: String,
        /// What was wrong.
        message: String,
    },
}

impl<A: Serialize + DeserializeOwned> Checkpoint<A> {
    /// The checkpoint path inside `run_dir`.
    pub fn path_in(run_dir: &Path) -> PathBuf {
        run_dir.join(FILE_NAME)
    }

    /// Write `run_dir/checkpoint.json` atomically.
    pub fn save(&self, run_dir: &Path) -> Result<(), CheckpointError> {
        let path = Self::path_in(run_dir);
        let json = serde_json::to_vec(self).map_err(|e| CheckpointError::Write {
            path: path.display().to_string(),
            source: std::io::Error::other(e),
        })?;
        write_atomic(&path, &json).map_err(|source| CheckpointError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    /// Read `run_dir/checkpoint.json`.
    pub fn load(run_dir: &Path) -> Result<Self, CheckpointError> {
        let path = Self::path_in(run_dir);
        let shown = path.display().to_string();
        let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Read {
            path: shown.clone(),
            source,
        })?;
        let cp: Self = serde_json::from_slice(&bytes).map_err(|e| CheckpointError::Invalid {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        if cp.format != FORMAT {
            return Err(CheckpointError::Invalid {
                path: shown,
                message: format!(
                    "format {} but this nxt-learn reads format {FORMAT}",
                    cp.format
                ),
            });
        }
        Ok(cp)
    }
}

/// Write `bytes` to `path` through a temporary file in the same directory and a rename, so
/// readers see the old or the new content, never a mix.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = temp_file_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.flush()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// A temporary file that ends up with the mode any other file gets: tempfile's default is
/// 0600, which made `q.json` and the rest unreadable to the group where `steps.csv` is not. On
/// Unix the mode is given to open(2), so the user's umask applies.
fn temp_file_in(dir: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tempfile::Builder::new()
            .permissions(std::fs::Permissions::from_mode(0o666))
            .tempfile_in(dir)
    }
    #[cfg(not(unix))]
    tempfile::NamedTempFile::new_in(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn atomic_writes_get_the_mode_of_any_other_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        let atomic = dir.path().join("q.json");
        write_atomic(&atomic, b"{}").unwrap();
        let plain = dir.path().join("steps.csv");
        std::fs::write(&plain, b"").unwrap();
        assert_eq!(mode(&atomic), mode(&plain));
    }

    fn sample(step: u64) -> Checkpoint<Vec<f64>> {
        Checkpoint {
            format: FORMAT,
            nxt_learn: crate::trace::VERSION.into(),
            task: "wander1".into(),
            config_path: None,
            config_text: "x = 1\n".into(),
            config_version: 2,
            port: "sim".into(),
            seed: 7,
            total_steps: 100,
            step,
            finished: false,
            record: true,
            agent: vec![0.5, -1.25],
        }
    }

    #[test]
    fn save_then_load_round_trips_and_replaces() {
        let dir = tempfile::tempdir().unwrap();
        sample(10).save(dir.path()).unwrap();
        sample(20).save(dir.path()).unwrap();
        let back: Checkpoint<Vec<f64>> = Checkpoint::load(dir.path()).unwrap();
        assert_eq!(back, sample(20));
        // Only the checkpoint remains: the temporary file was renamed, not left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn garbage_and_missing_files_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let e = Checkpoint::<Vec<f64>>::load(dir.path()).unwrap_err();
        assert!(e.to_string().contains("is this a run directory"), "{e}");
        std::fs::write(dir.path().join(FILE_NAME), b"{\"format\": 1, \"tru").unwrap();
        let e = Checkpoint::<Vec<f64>>::load(dir.path()).unwrap_err();
        assert!(e.to_string().contains("not a valid checkpoint"), "{e}");
    }
}
