//! Run-directory ownership: one process at a time learns into (or resumes) a run directory.
//!
//! Why: two runs writing one directory interleave CSV rows and tear trace lines, and two
//! resumes of one checkpoint both append, so the files stop agreeing. An exclusive OS lock on
//! `<run>/.lock` is held for the life of the run; the OS drops it when the process ends, however
//! it ends (kill -9 included), so a stale lock never blocks a resume. The file keeps the
//! holder's pid so the refusal can name it. Key type: [`RunLock`].

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside a run directory.
pub(crate) const LOCK_FILE: &str = ".lock";

/// Why a run directory could not be locked.
#[derive(Debug, thiserror::Error)]
pub(crate) enum LockError {
    /// Another process holds the lock.
    #[error(
        "{dir} is in use by {holder}: wait for it to end (or stop it), or pick another --run-dir"
    )]
    InUse {
        /// The run directory.
        dir: PathBuf,
        /// "pid N", or "another process" when the pid could not be read.
        holder: String,
    },
    /// The lock file could not be created or locked.
    #[error("cannot lock {path}: {cause}")]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The OS error.
        cause: std::io::Error,
    },
}

/// An exclusive hold on a run directory, released on drop (and by the OS at process exit).
#[derive(Debug)]
pub(crate) struct RunLock {
    file: File,
}

impl RunLock {
    /// Lock `dir` (which must exist) for this process, or say who holds it.
    pub(crate) fn acquire(dir: &Path) -> Result<Self, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |cause| LockError::Io {
            path: path.clone(),
            cause,
        };
        // Not truncated before the lock is ours: the holder's pid must stay readable.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let holder = match file.read_to_string(&mut text) {
                    Ok(_) if !text.trim().is_empty() => format!("pid {}", text.trim()),
                    _ => "another process".to_string(),
                };
                return Err(LockError::InUse {
                    dir: dir.to_path_buf(),
                    holder,
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
        let pid = std::process::id();
        let written = file
            .set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{pid}"))
            .and_then(|()| file.flush());
        if let Err(e) = written {
            // The lock itself holds; only the pid in the message of a second run is lost.
            tracing::debug!("cannot write the pid into {}: {e}", path.display());
        }
        Ok(Self { file })
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_names_the_holder_and_a_released_lock_is_free() {
        let dir = tempfile::tempdir().unwrap();
        let first = RunLock::acquire(dir.path()).unwrap();
        let second = RunLock::acquire(dir.path()).unwrap_err();
        let msg = second.to_string();
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        RunLock::acquire(dir.path()).unwrap();
    }
}
