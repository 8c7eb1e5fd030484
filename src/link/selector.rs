//! The `--port` string: which brick to talk to and how. Parsing makes no syscalls; opening the
//! link is [`crate::link::open`]'s job.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// Where the brick is. `Display` prints the same string `FromStr` reads.
///
/// ```
/// use nxt_learn::link::LinkSelector;
/// let s: LinkSelector = "sim:scenario-b".parse().unwrap();
/// assert_eq!(s.to_string(), "sim:scenario-b");
/// let bare: LinkSelector = "/dev/rfcomm0".parse().unwrap();
/// assert_eq!(bare.to_string(), "bt:/dev/rfcomm0");
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkSelector {
    /// `usb` (first NXT) or `usb:SERIAL` (the brick whose serial string, its BT address, matches).
    Usb {
        /// Serial string to match, if any.
        serial: Option<String>,
    },
    /// `bt:PATH`, or a bare device path (`/dev/rfcomm0`, `COM5`, `/dev/tty.NXT-DevB-1`).
    Bluetooth {
        /// The serial device.
        path: PathBuf,
    },
    /// `sim` (scenario A) or `sim:WORLD` (a world name from `configs/worlds/` or a TOML path).
    Sim {
        /// World name or path, if not the default.
        world: Option<String>,
    },
    /// `replay:FILE`: play a recorded `trace.jsonl` back.
    Replay {
        /// The recording.
        file: PathBuf,
    },
}

/// Why a `--port` string was not understood.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("unknown port {given:?}: expected usb, usb:SERIAL, bt:PATH, a device path such as /dev/rfcomm0 or COM5, sim, sim:WORLD or replay:FILE")]
pub struct SelectorError {
    /// What the user typed.
    pub given: String,
}

impl FromStr for LinkSelector {
    type Err = SelectorError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || SelectorError {
            given: s.to_string(),
        };
        let (kind, rest) = match s.split_once(':') {
            Some((k, r)) => (k, Some(r)),
            None => (s, None),
        };
        let nonempty = |r: Option<&str>| r.filter(|r| !r.is_empty()).map(str::to_string);
        match kind {
            "usb" => Ok(LinkSelector::Usb {
                serial: nonempty(rest),
            }),
            "sim" => Ok(LinkSelector::Sim {
                world: nonempty(rest),
            }),
            "bt" | "bluetooth" => nonempty(rest)
                .map(|p| LinkSelector::Bluetooth { path: p.into() })
                .ok_or_else(err),
            "replay" => nonempty(rest)
                .map(|p| LinkSelector::Replay { file: p.into() })
                .ok_or_else(err),
            _ if looks_like_device(s) => Ok(LinkSelector::Bluetooth { path: s.into() }),
            _ => Err(err()),
        }
    }
}

/// A bare path is taken as a serial device: absolute paths and Windows COM ports.
fn looks_like_device(s: &str) -> bool {
    let upper = s.to_ascii_uppercase();
    s.starts_with('/')
        || s.starts_with("./")
        || (upper.starts_with("COM") && s.len() > 3 && s[3..].chars().all(|c| c.is_ascii_digit()))
        || upper.starts_with(r"\\.\COM")
}

impl fmt::Display for LinkSelector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkSelector::Usb { serial: None } => write!(f, "usb"),
            LinkSelector::Usb { serial: Some(s) } => write!(f, "usb:{s}"),
            LinkSelector::Bluetooth { path } => write!(f, "bt:{}", path.display()),
            LinkSelector::Sim { world: None } => write!(f, "sim"),
            LinkSelector::Sim { world: Some(w) } => write!(f, "sim:{w}"),
            LinkSelector::Replay { file } => write!(f, "replay:{}", file.display()),
        }
    }
}

impl LinkSelector {
    /// This selector with a bare `sim` naming `world`: `sim` means the task's world, and a
    /// run's trace, page and connector all name it.
    pub fn with_world(&self, world: &str) -> LinkSelector {
        match self {
            LinkSelector::Sim { world: None } => LinkSelector::Sim {
                world: Some(world.to_string()),
            },
            p => p.clone(),
        }
    }

    /// The transport kind this selector opens.
    pub fn kind(&self) -> super::LinkKind {
        match self {
            LinkSelector::Usb { .. } => super::LinkKind::Usb,
            LinkSelector::Bluetooth { .. } => super::LinkKind::Bluetooth,
            LinkSelector::Sim { .. } => super::LinkKind::Sim,
            LinkSelector::Replay { .. } => super::LinkKind::Replay,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_round_trips() {
        for s in [
            "usb",
            "usb:00:16:53:0A:0B:0C",
            "bt:/dev/rfcomm0",
            "bt:COM5",
            "sim",
            "sim:scenario-c",
            "sim:configs/worlds/open.toml",
            "replay:tests/fixtures/wander1.jsonl",
        ] {
            let sel: LinkSelector = s.parse().unwrap();
            assert_eq!(sel.to_string(), s);
            assert_eq!(sel.to_string().parse::<LinkSelector>().unwrap(), sel);
        }
    }

    #[test]
    fn bare_device_paths_are_bluetooth() {
        for s in ["/dev/rfcomm0", "COM5", "/dev/tty.NXT-DevB-1", "./pty-link"] {
            let sel: LinkSelector = s.parse().unwrap();
            assert!(matches!(sel, LinkSelector::Bluetooth { .. }), "{s}");
        }
    }

    #[test]
    fn nonsense_lists_the_choices() {
        let e = "wifi".parse::<LinkSelector>().unwrap_err();
        assert!(e.to_string().contains("usb, usb:SERIAL, bt:PATH"));
        assert!("bt:".parse::<LinkSelector>().is_err());
        assert!("replay".parse::<LinkSelector>().is_err());
    }
}
