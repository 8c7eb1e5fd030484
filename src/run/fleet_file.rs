//! `fleet.json`, the file that makes a directory a fleet directory: the bricks, their ports
//! and seeds, and how they share. Read by the fleet, the fleet's page, `report` and `relearn`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The fleet file's name in a fleet directory.
pub const FLEET_FILE: &str = "fleet.json";
/// Version of `fleet.json`.
pub const FORMAT: u32 = 1;

/// How the bricks of a fleet share what they learn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Share {
    /// Each brick learns alone (its own agent).
    #[default]
    None,
    /// Every brick's transitions update one agent, and every brick acts from it.
    Experience,
}

impl std::fmt::Display for Share {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Share::None => "none",
            Share::Experience => "experience",
        })
    }
}

/// One brick of a fleet, as `fleet.json` names it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FleetBrick {
    /// The brick's name: its run directory inside the fleet directory, and how controls
    /// address it.
    pub name: String,
    /// Its `--port`.
    pub port: String,
    /// The seed its run was started with.
    pub seed: u64,
}

/// `fleet.json`: what a fleet directory holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FleetFile {
    /// [`FORMAT`].
    pub format: u32,
    /// The nxt-learn version that wrote it.
    pub nxt_learn: String,
    /// Task name.
    pub task: String,
    /// The fleet's seed (brick i: seed + i; the shared agent: seed).
    pub seed: u64,
    /// How the bricks share.
    pub share: Share,
    /// The shared agent's turns were ordered by the virtual clocks (`--speed max`), so a
    /// replay repeats them.
    pub ordered: bool,
    /// The bricks, in index order.
    pub bricks: Vec<FleetBrick>,
}

/// Why `fleet.json` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum FleetFileError {
    /// The file is missing or unreadable.
    #[error("cannot read {}", path.display())]
    Read {
        /// `fleet.json`.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not JSON of a fleet file's shape.
    #[error("{} is not a fleet file", path.display())]
    Parse {
        /// `fleet.json`.
        path: PathBuf,
        /// Where and why it does not parse.
        #[source]
        source: serde_json::Error,
    },
    /// A format this build does not read.
    #[error("{} has format {found}; this nxt-learn reads format {FORMAT}", path.display())]
    Format {
        /// `fleet.json`.
        path: PathBuf,
        /// The file's `format`.
        found: u32,
    },
}

impl FleetFile {
    /// Read `dir/fleet.json`.
    pub fn read(dir: &Path) -> Result<Self, FleetFileError> {
        let path = dir.join(FLEET_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(source) => return Err(FleetFileError::Read { path, source }),
        };
        let f: Self = match serde_json::from_str(&text) {
            Ok(f) => f,
            Err(source) => return Err(FleetFileError::Parse { path, source }),
        };
        if f.format != FORMAT {
            return Err(FleetFileError::Format {
                path,
                found: f.format,
            });
        }
        Ok(f)
    }
}

/// True when `dir` is a fleet directory.
pub fn is_fleet_dir(dir: &Path) -> bool {
    dir.join(FLEET_FILE).is_file()
}
