//! The link model: how long an exchange takes on a simulated transport (`none`, `usb`,
//! `bluetooth`, after Part II §7 of the protocol reference) and which faults to inject
//! (drop a reply, delay one, corrupt a byte, disconnect at a time). Applied the same way on the
//! in-process sim link and on the pty server. Pure: times in, times out.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// Which transport's timing to imitate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkModelKind {
    /// No transport delay: only the firmware's 1 ms pass.
    #[default]
    None,
    /// ≈1–2 ms per exchange.
    Usb,
    /// ≈30 ms turnaround before a reply, a few ms per telegram sent.
    Bluetooth,
}

impl FromStr for LinkModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(Self::None),
            "usb" => Ok(Self::Usb),
            "bluetooth" | "bt" => Ok(Self::Bluetooth),
            _ => Err(format!(
                "unknown link model {s:?}: expected none, usb or bluetooth"
            )),
        }
    }
}

impl fmt::Display for LinkModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::None => "none",
            Self::Usb => "usb",
            Self::Bluetooth => "bluetooth",
        })
    }
}

/// A fault to inject, counted in exchanges (1-based, every telegram sent counts) or in time
/// since the link opened.
///
/// Spelled on the command line as `drop-reply@N`, `delay@N:MS`, `corrupt@N:BYTE`,
/// `disconnect@MS` (milliseconds since the link opened).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", tag = "fault")]
pub enum Fault {
    /// The reply to exchange N never comes.
    DropReply {
        /// Which exchange.
        exchange: u64,
    },
    /// The reply to exchange N comes this much later than it would.
    Delay {
        /// Which exchange.
        exchange: u64,
        /// Extra delay.
        by: Duration,
    },
    /// Byte `byte` of the reply to exchange N is flipped (xor 0xFF).
    Corrupt {
        /// Which exchange.
        exchange: u64,
        /// Byte index in the reply telegram (without any length prefix).
        byte: usize,
    },
    /// From this time on the link is gone: every exchange fails with "disconnected".
    DisconnectAt {
        /// Time since the link opened.
        at: Duration,
    },
}

impl FromStr for Fault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            format!(
                "bad fault {s:?}: expected drop-reply@N, delay@N:MS, corrupt@N:BYTE or disconnect@MS"
            )
        };
        let (kind, arg) = s.split_once('@').ok_or_else(bad)?;
        let num = |t: &str| t.parse::<u64>().map_err(|_| bad());
        match kind {
            "drop-reply" => Ok(Fault::DropReply {
                exchange: num(arg)?,
            }),
            "delay" => {
                let (n, ms) = arg.split_once(':').ok_or_else(bad)?;
                Ok(Fault::Delay {
                    exchange: num(n)?,
                    by: Duration::from_millis(num(ms)?),
                })
            }
            "corrupt" => {
                let (n, b) = arg.split_once(':').ok_or_else(bad)?;
                Ok(Fault::Corrupt {
                    exchange: num(n)?,
                    byte: num(b)? as usize,
                })
            }
            "disconnect" => Ok(Fault::DisconnectAt {
                at: Duration::from_millis(num(arg)?),
            }),
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::DropReply { exchange } => write!(f, "drop-reply@{exchange}"),
            Fault::Delay { exchange, by } => write!(f, "delay@{exchange}:{}", by.as_millis()),
            Fault::Corrupt { exchange, byte } => write!(f, "corrupt@{exchange}:{byte}"),
            Fault::DisconnectAt { at } => write!(f, "disconnect@{}", at.as_millis()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_round_trip() {
        for s in [
            "drop-reply@12",
            "delay@3:250",
            "corrupt@7:2",
            "disconnect@5000",
        ] {
            let f: Fault = s.parse().unwrap();
            assert_eq!(f.to_string(), s);
        }
        assert!("explode@1".parse::<Fault>().is_err());
        assert!("delay@3".parse::<Fault>().is_err());
    }
}
