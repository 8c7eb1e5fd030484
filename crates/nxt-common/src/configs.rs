//! Finding configuration files: a name (`wander1`, `scenario-b`, `robot`) or a path.
//!
//! A name is looked up in `./configs/` first (so users can edit the shipped files), then in the
//! copies embedded in the binary, so `nxt-learn --port sim` works from any directory.
//! A path (anything with a `/` or ending in `.toml`/`.json`) is read as is.

use std::path::{Path, PathBuf};

/// Which folder of `configs/` a name lives in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigKind {
    /// `configs/<name>.toml`: tasks (wander1/2/3) and the robot.
    Top,
    /// `configs/worlds/<name>.toml`
    World,
    /// `configs/models/<name>.json`
    Model,
}

impl ConfigKind {
    fn dir(self) -> &'static str {
        match self {
            ConfigKind::Top => "configs",
            ConfigKind::World => "configs/worlds",
            ConfigKind::Model => "configs/models",
        }
    }
    fn ext(self) -> &'static str {
        match self {
            ConfigKind::Model => "json",
            _ => "toml",
        }
    }
}

/// Files compiled into the binary: (kind, name, text).
const EMBEDDED: &[(ConfigKind, &str, &str)] = &[
    (
        ConfigKind::Top,
        "wander1",
        include_str!("../../../configs/wander1.toml"),
    ),
    (
        ConfigKind::Top,
        "wander2",
        include_str!("../../../configs/wander2.toml"),
    ),
    (
        ConfigKind::Top,
        "wander3",
        include_str!("../../../configs/wander3.toml"),
    ),
    (
        ConfigKind::Top,
        "robot",
        include_str!("../../../configs/robot.toml"),
    ),
    (
        ConfigKind::World,
        "scenario-a",
        include_str!("../../../configs/worlds/scenario-a.toml"),
    ),
    (
        ConfigKind::World,
        "scenario-b",
        include_str!("../../../configs/worlds/scenario-b.toml"),
    ),
    (
        ConfigKind::World,
        "scenario-c",
        include_str!("../../../configs/worlds/scenario-c.toml"),
    ),
    (
        ConfigKind::World,
        "open",
        include_str!("../../../configs/worlds/open.toml"),
    ),
    (
        ConfigKind::Model,
        "wander1-counts",
        include_str!("../../../configs/models/wander1-counts.json"),
    ),
];

/// A config's text and where it came from (a path, or `<embedded>/name`), for error messages.
#[derive(Debug, Clone)]
pub struct ConfigSource {
    /// Shown in errors as `origin:line:column`.
    pub origin: String,
    /// The file on disk, when there is one (watched for live tuning).
    pub path: Option<PathBuf>,
    /// The text.
    pub text: String,
}

/// Why a config could not be found or read.
#[derive(Debug, thiserror::Error)]
pub enum FindError {
    /// Neither a file nor a known name.
    #[error("no {kind} named {name:?} (looked for {looked}); known: {known}")]
    Unknown {
        /// What was asked for.
        name: String,
        /// "task", "world", "model".
        kind: &'static str,
        /// Where we looked.
        looked: String,
        /// The embedded names of that kind.
        known: String,
    },
    /// The file exists but could not be read. The OS error is part of the message (not a
    /// chained source), because task loading keeps only the text.
    #[error("cannot read {path}: {cause}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        cause: std::io::Error,
    },
}

fn is_path(name: &str) -> bool {
    name.contains('/') || name.contains('\\') || name.ends_with(".toml") || name.ends_with(".json")
}

/// Read a file into a [`ConfigSource`].
pub fn read_path(path: &Path) -> Result<ConfigSource, FindError> {
    let text = std::fs::read_to_string(path).map_err(|cause| FindError::Read {
        path: path.display().to_string(),
        cause,
    })?;
    Ok(ConfigSource {
        origin: path.display().to_string(),
        path: Some(path.to_path_buf()),
        text,
    })
}

/// Find a config by name or path (see the module doc for the order).
pub fn find(kind: ConfigKind, name: &str) -> Result<ConfigSource, FindError> {
    if is_path(name) {
        return read_path(Path::new(name));
    }
    let on_disk = Path::new(kind.dir()).join(format!("{name}.{}", kind.ext()));
    if on_disk.is_file() {
        return read_path(&on_disk);
    }
    if let Some((_, n, text)) = EMBEDDED.iter().find(|(k, n, _)| *k == kind && *n == name) {
        return Ok(ConfigSource {
            origin: format!("<embedded>/{}/{n}.{}", kind.dir(), kind.ext()),
            path: None,
            text: (*text).to_string(),
        });
    }
    let label = match kind {
        ConfigKind::Top => "task",
        ConfigKind::World => "world",
        ConfigKind::Model => "model",
    };
    Err(FindError::Unknown {
        name: name.to_string(),
        kind: label,
        looked: on_disk.display().to_string(),
        known: names(kind).join(", "),
    })
}

/// The embedded names of one kind (for `--help` and error messages).
pub fn names(kind: ConfigKind) -> Vec<&'static str> {
    EMBEDDED
        .iter()
        .filter(|(k, n, _)| *k == kind && *n != "robot")
        .map(|(_, n, _)| *n)
        .collect()
}

/// A problem at a place in a config file, shown as `origin:line:column: message`. Task, robot
/// and world errors all carry one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{origin}:{line}:{column}: {message}")]
pub struct Located {
    /// The file (or `<embedded>/…`).
    pub origin: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// What is wrong and what to try.
    pub message: String,
}

impl Located {
    /// The problem `message` at byte `offset` of `text`, the contents of `origin`.
    pub fn at(text: &str, origin: &str, offset: usize, message: impl Into<String>) -> Self {
        let (line, column) = line_col(text, offset);
        Self {
            origin: origin.to_string(),
            line,
            column,
            message: message.into(),
        }
    }
}

/// Turn a byte offset into 1-based (line, column), for `file:line:column` errors.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_from_one() {
        let t = "a = 1\nbb = x\n";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 6), (2, 1));
        assert_eq!(line_col(t, 11), (2, 6));
    }

    #[test]
    fn embedded_world_found_by_name() {
        let src = find(ConfigKind::World, "scenario-a").unwrap();
        assert!(!src.text.is_empty());
        assert!(find(ConfigKind::World, "nowhere").is_err());
    }
}
