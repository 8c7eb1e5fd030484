//! The link model: how long an exchange takes on a simulated transport (`none`, `usb`,
//! `bluetooth`, after Part II §7 of the protocol reference) and which faults to inject
//! (drop a reply, delay one, corrupt a byte, disconnect at a time). Applied the same way on the
//! in-process sim link and on the pty server. Pure: times in, times out.
//!
//! Key types: [`LinkModel`] (delays with seeded jitter) and [`FaultPlan`] (which reply is
//! dropped, delayed or corrupted, and when the link disconnects).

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

/// The timing of one simulated transport, with seeded jitter (Part II §7's model table).
///
/// USB: 0.5–1 ms each way (RTT ≈ 1–3 ms with the 1 ms pass). Bluetooth: 10–20 ms request →
/// brick, 15–30 ms reply → host (RTT ≈ 30–60 ms), no-reply telegrams cost 5–7 ms of send time
/// and consecutive sends are spaced ≥ 5 ms.
#[derive(Debug, Clone)]
pub struct LinkModel {
    kind: LinkModelKind,
    rng: rand_chacha::ChaCha8Rng,
    last_send: Option<Duration>,
    last_arrival: Duration,
}

impl LinkModel {
    /// A model of `kind` whose jitter comes from `seed`.
    pub fn new(kind: LinkModelKind, seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            kind,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x4c49_4e4b),
            last_send: None,
            last_arrival: Duration::ZERO,
        }
    }

    /// Which transport this imitates.
    pub fn kind(&self) -> LinkModelKind {
        self.kind
    }

    fn uniform_us(&mut self, lo_us: u64, hi_us: u64) -> Duration {
        use rand::Rng;
        Duration::from_micros(self.rng.gen_range(lo_us..=hi_us))
    }

    /// When a telegram written at `now` may start going out: Bluetooth keeps ≥ 5 ms between
    /// consecutive sends; the others send at once.
    pub fn send_start(&mut self, now: Duration) -> Duration {
        let start = match (self.kind, self.last_send) {
            (LinkModelKind::Bluetooth, Some(last)) => now.max(last + Duration::from_millis(5)),
            _ => now,
        };
        self.last_send = Some(start);
        start
    }

    /// Time from the host writing a telegram to the brick having it.
    pub fn request_delay(&mut self) -> Duration {
        match self.kind {
            LinkModelKind::None => Duration::ZERO,
            LinkModelKind::Usb => self.uniform_us(500, 1000),
            LinkModelKind::Bluetooth => self.uniform_us(10_000, 20_000),
        }
    }

    /// When a telegram sent at `sent` reaches the brick: `sent` + the request delay, but never
    /// before the telegram sent ahead of it (a byte stream keeps its order whatever the jitter).
    pub fn arrival(&mut self, sent: Duration) -> Duration {
        let at = (sent + self.request_delay()).max(self.last_arrival);
        self.last_arrival = at;
        at
    }

    /// Time from the brick writing a reply to the host having it.
    pub fn reply_delay(&mut self) -> Duration {
        match self.kind {
            LinkModelKind::None => Duration::ZERO,
            LinkModelKind::Usb => self.uniform_us(500, 1000),
            LinkModelKind::Bluetooth => self.uniform_us(15_000, 30_000),
        }
    }

    /// What sending a no-reply telegram costs the host.
    pub fn send_cost(&mut self) -> Duration {
        match self.kind {
            LinkModelKind::None => Duration::ZERO,
            LinkModelKind::Usb => self.uniform_us(200, 500),
            LinkModelKind::Bluetooth => self.uniform_us(5_000, 7_000),
        }
    }
}

/// What happens to one reply under the fault plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReplyFate {
    /// Deliver it, this much later than the model says.
    Deliver {
        /// Extra delay (zero when no delay fault applies).
        extra: Duration,
    },
    /// It never arrives.
    Drop,
}

/// The faults of one link, looked up by exchange number (1-based) and time since opening.
#[derive(Debug, Clone, Default)]
pub struct FaultPlan {
    faults: Vec<Fault>,
}

impl FaultPlan {
    /// A plan from the command-line faults.
    pub fn new(faults: &[Fault]) -> Self {
        Self {
            faults: faults.to_vec(),
        }
    }

    /// True when the link is gone at `since_open`.
    pub fn disconnected(&self, since_open: Duration) -> bool {
        self.faults
            .iter()
            .any(|f| matches!(f, Fault::DisconnectAt { at } if since_open >= *at))
    }

    /// Apply the faults for exchange `n` to its reply (corrupting bytes in place).
    pub fn on_reply(&self, n: u64, reply: &mut [u8]) -> ReplyFate {
        let mut extra = Duration::ZERO;
        for f in &self.faults {
            match f {
                Fault::DropReply { exchange } if *exchange == n => return ReplyFate::Drop,
                Fault::Delay { exchange, by } if *exchange == n => extra += *by,
                Fault::Corrupt { exchange, byte } if *exchange == n => {
                    if let Some(b) = reply.get_mut(*byte) {
                        *b ^= 0xFF;
                    }
                }
                _ => {}
            }
        }
        ReplyFate::Deliver { extra }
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

    #[test]
    fn bluetooth_round_trips_stay_in_the_model_band() {
        let mut m = LinkModel::new(LinkModelKind::Bluetooth, 7);
        for _ in 0..200 {
            let rtt = m.request_delay() + m.reply_delay();
            assert!(rtt >= Duration::from_millis(25) && rtt <= Duration::from_millis(50));
        }
        let a = m.arrival(Duration::from_millis(10));
        assert!(m.arrival(Duration::ZERO) >= a, "arrivals keep their order");
        let t0 = m.send_start(Duration::ZERO);
        let t1 = m.send_start(Duration::ZERO);
        assert_eq!(t1 - t0, Duration::from_millis(5));
    }

    #[test]
    fn usb_is_fast_and_none_is_instant() {
        let mut u = LinkModel::new(LinkModelKind::Usb, 1);
        assert!(u.request_delay() <= Duration::from_millis(1));
        let mut n = LinkModel::new(LinkModelKind::None, 1);
        assert_eq!(n.request_delay() + n.reply_delay(), Duration::ZERO);
    }

    #[test]
    fn faults_apply_to_their_exchange_only() {
        let plan = FaultPlan::new(&[
            "drop-reply@2".parse().unwrap(),
            "corrupt@3:1".parse().unwrap(),
            "delay@4:250".parse().unwrap(),
            "disconnect@5000".parse().unwrap(),
        ]);
        let mut r = vec![0x02, 0x0B, 0x00];
        assert_eq!(
            plan.on_reply(1, &mut r),
            ReplyFate::Deliver {
                extra: Duration::ZERO
            }
        );
        assert_eq!(plan.on_reply(2, &mut r), ReplyFate::Drop);
        plan.on_reply(3, &mut r);
        assert_eq!(r, vec![0x02, 0xF4, 0x00]);
        assert_eq!(
            plan.on_reply(4, &mut r),
            ReplyFate::Deliver {
                extra: Duration::from_millis(250)
            }
        );
        assert!(!plan.disconnected(Duration::from_millis(4999)));
        assert!(plan.disconnected(Duration::from_millis(5000)));
    }
}
