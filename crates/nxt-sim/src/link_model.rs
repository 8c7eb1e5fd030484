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

/// The transport a link model imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Transport {
    /// No transport delay: only the firmware's 1 ms pass.
    #[default]
    None,
    /// ≈1–2 ms per exchange.
    Usb,
    /// ≈30 ms turnaround before a reply, a few ms per telegram sent.
    Bluetooth,
}

/// Which transport's timing to imitate, plus an optional extra one-way delay (the same on the
/// way to the brick and back), for measuring how learning degrades with latency.
///
/// Spelled `none`, `usb`, `bluetooth` (or `bt`), each optionally followed by `+MSms`:
/// `bluetooth+40ms` is the bluetooth model with 40 ms added to every request's and every
/// reply's trip, so a round trip is 80 ms longer. The transport's own timing is unchanged.
/// The associated constants [`LinkModelKind::None`], [`LinkModelKind::Usb`] and
/// [`LinkModelKind::Bluetooth`] are the plain models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct LinkModelKind {
    transport: Transport,
    /// Added to each one-way trip, in microseconds.
    extra_us: u32,
}

#[allow(non_upper_case_globals)]
impl LinkModelKind {
    /// No transport delay.
    pub const None: Self = Self::plain(Transport::None);
    /// USB timing.
    pub const Usb: Self = Self::plain(Transport::Usb);
    /// Bluetooth timing.
    pub const Bluetooth: Self = Self::plain(Transport::Bluetooth);

    const fn plain(transport: Transport) -> Self {
        Self {
            transport,
            extra_us: 0,
        }
    }

    /// The transport imitated.
    pub fn transport(self) -> Transport {
        self.transport
    }

    /// How much one request's delay may differ from the next one's (the spread of
    /// [`LinkModel::request_delay`]; the extra delay is the same for every telegram).
    pub fn request_jitter(self) -> Duration {
        match self.transport {
            Transport::None => Duration::ZERO,
            Transport::Usb => Duration::from_micros(500),
            Transport::Bluetooth => Duration::from_millis(10),
        }
    }

    /// The extra one-way delay.
    pub fn extra_delay(self) -> Duration {
        Duration::from_micros(u64::from(self.extra_us))
    }

    /// The same model with `d` added to each one-way trip (whole microseconds, at most ≈71 min).
    pub fn with_extra_delay(self, d: Duration) -> Self {
        Self {
            extra_us: u32::try_from(d.as_micros()).unwrap_or(u32::MAX),
            ..self
        }
    }
}

impl FromStr for LinkModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            format!(
                "unknown link model {s:?}: expected none, usb or bluetooth, optionally with an \
                 extra one-way delay such as bluetooth+40ms"
            )
        };
        let (base, extra) = match s.split_once('+') {
            Some((b, e)) => (b, Some(e)),
            None => (s, None),
        };
        let transport = match base {
            "none" => Transport::None,
            "usb" => Transport::Usb,
            "bluetooth" | "bt" => Transport::Bluetooth,
            _ => return Err(bad()),
        };
        let kind = Self::plain(transport);
        match extra {
            None => Ok(kind),
            Some(e) => {
                let ms = e.strip_suffix("ms").ok_or_else(bad)?;
                let ms: u32 = ms.parse().map_err(|_| bad())?;
                if ms > 60_000 {
                    return Err(format!(
                        "link model {s:?}: an extra delay of more than 60000 ms is no link"
                    ));
                }
                Ok(kind.with_extra_delay(Duration::from_millis(u64::from(ms))))
            }
        }
    }
}

impl fmt::Display for LinkModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self.transport {
            Transport::None => "none",
            Transport::Usb => "usb",
            Transport::Bluetooth => "bluetooth",
        })?;
        if self.extra_us > 0 {
            let us = self.extra_us;
            if us.is_multiple_of(1000) {
                write!(f, "+{}ms", us / 1000)?;
            } else {
                write!(f, "+{}.{:03}ms", us / 1000, us % 1000)?;
            }
        }
        Ok(())
    }
}

impl serde::Serialize for LinkModelKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for LinkModelKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// A fault to inject, counted in exchanges or in time since the link opened.
///
/// Count semantics (docs/simulator.md, "Faults and what each one counts", says the same):
///
/// * `drop-reply@N`, `delay@N:MS`, `corrupt@N:BYTE` name **exchange N**: the N-th telegram
///   (1-based) the program sends over the run's sim links, with or without reply; each
///   telegram of a pipelined batch counts; links reopened after a disconnect go on counting,
///   so each fires at most once per run. On the pty server N is the N-th telegram received
///   since it started. They act on the reply, so naming a no-reply telegram (type 0x80/0x81)
///   does nothing and is reported with a warning when it happens.
/// * `disconnect@MS` fires **once per run**: MS milliseconds after the first link opened the
///   link is lost, and links reopened later stay up. `disconnect@MS/every` fires on every
///   link, MS after each (re)open.
/// * `stall@MS`: MS milliseconds after each link opened the wheels are held for good (a
///   reopened sim link is a fresh brick and robot, so it stalls again MS after opening). The
///   link itself stays up; only the world changes ([`crate::world::World::set_jammed`]).
/// * `battery-drain` (no count): the virtual battery drains with use as a real one does
///   (about 0.3 mV/s under wander power), so a long run stops for a low battery; without it
///   the charge stays at its start. A reopened sim link or a resume is a fresh brick with a
///   full battery.
/// * `drop-back-to-back` (no count): the brick's Bluetooth UART takes one reply at a time and
///   holds each 5 ms, so every reply produced while an earlier one is still going out is
///   dropped (see [`crate::firmware::bt_uart`]). Replies to telegrams sent one at a time
///   are untouched; only pipelined requests lose replies. Bluetooth interface only.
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
        /// Fire on every reopened link too (`/every`), not only the first.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        every: bool,
    },
    /// Replies produced while an earlier reply is still being sent are dropped.
    DropBackToBack,
    /// The virtual battery drains with use.
    BatteryDrain,
    /// From this time after a link opened the robot's wheels are held (a jammed gear train, a
    /// robot wedged by its wheels): the motors draw their power, the tachos stop.
    Stall {
        /// Time since the link opened.
        at: Duration,
    },
}

/// How long the `drop-back-to-back` fault's radio holds each reply.
pub const BACK_TO_BACK_HOLD: Duration = Duration::from_millis(5);

impl Fault {
    /// True for the faults that act on the reply of one numbered exchange.
    pub fn reply_exchange(&self) -> Option<u64> {
        match self {
            Fault::DropReply { exchange }
            | Fault::Delay { exchange, .. }
            | Fault::Corrupt { exchange, .. } => Some(*exchange),
            _ => None,
        }
    }
}

impl FromStr for Fault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            format!(
                "bad fault {s:?}: expected drop-reply@N, delay@N:MS, corrupt@N:BYTE, \
                 disconnect@MS, disconnect@MS/every, stall@MS, drop-back-to-back or battery-drain"
            )
        };
        if s == "drop-back-to-back" {
            return Ok(Fault::DropBackToBack);
        }
        if s == "battery-drain" {
            return Ok(Fault::BatteryDrain);
        }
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
                    byte: usize::try_from(num(b)?).map_err(|_| bad())?,
                })
            }
            "disconnect" => {
                let (ms, every) = match arg.split_once('/') {
                    Some((ms, "every")) => (ms, true),
                    Some(_) => return Err(bad()),
                    None => (arg, false),
                };
                Ok(Fault::DisconnectAt {
                    at: Duration::from_millis(num(ms)?),
                    every,
                })
            }
            "stall" => Ok(Fault::Stall {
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
            Fault::DisconnectAt { at, every } => {
                write!(f, "disconnect@{}", at.as_millis())?;
                if *every {
                    f.write_str("/every")?;
                }
                Ok(())
            }
            Fault::DropBackToBack => f.write_str("drop-back-to-back"),
            Fault::BatteryDrain => f.write_str("battery-drain"),
            Fault::Stall { at } => write!(f, "stall@{}", at.as_millis()),
        }
    }
}

/// The fault state shared by every sim link of one run, packed in the `AtomicU64` that
/// `OpenOptions::exchanges` already shares between reopened links: the low 62 bits count
/// exchanges, bit 63 records that a once-per-run disconnect has fired. (Packed so that the
/// state survives a reopen without a new field in `OpenOptions`; a sim connector owning the
/// state can make it a struct.)
#[derive(Debug, Clone, Copy)]
pub struct SharedFaultState<'a>(pub &'a std::sync::atomic::AtomicU64);

const DISCONNECT_FIRED: u64 = 1 << 63;
const COUNT_MASK: u64 = (1 << 62) - 1;

impl SharedFaultState<'_> {
    /// Count `n` exchanges; returns the number of the first (1-based).
    pub fn count(&self, n: u64) -> u64 {
        use std::sync::atomic::Ordering;
        (self.0.fetch_add(n, Ordering::SeqCst) & COUNT_MASK) + 1
    }

    /// Exchanges counted so far.
    pub fn exchanges(&self) -> u64 {
        self.0.load(std::sync::atomic::Ordering::SeqCst) & COUNT_MASK
    }

    /// Record that the once-per-run disconnect fired.
    pub fn mark_disconnected(&self) {
        self.0
            .fetch_or(DISCONNECT_FIRED, std::sync::atomic::Ordering::SeqCst);
    }

    /// True once the once-per-run disconnect has fired on some link of the run.
    pub fn disconnect_fired(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::SeqCst) & DISCONNECT_FIRED != 0
    }
}

/// The timing of one simulated transport, with seeded jitter (Part II §7's model table), plus
/// the kind's extra one-way delay on each request and reply (not on the send cost: the extra
/// delay is latency in flight, not time the host spends writing).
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
        let start = match (self.kind.transport(), self.last_send) {
            (Transport::Bluetooth, Some(last)) => now.max(last + Duration::from_millis(5)),
            _ => now,
        };
        self.last_send = Some(start);
        start
    }

    /// Time from the host writing a telegram to the brick having it.
    pub fn request_delay(&mut self) -> Duration {
        self.transit_delay(10_000, 20_000)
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
        self.transit_delay(15_000, 30_000)
    }

    /// One telegram's time on the wire: none in-process, 0.5–1 ms over USB, `bt_lo_us` to
    /// `bt_hi_us` over Bluetooth, plus the link's extra delay.
    fn transit_delay(&mut self, bt_lo_us: u64, bt_hi_us: u64) -> Duration {
        let base = match self.kind.transport() {
            Transport::None => Duration::ZERO,
            Transport::Usb => self.uniform_us(500, 1000),
            Transport::Bluetooth => self.uniform_us(bt_lo_us, bt_hi_us),
        };
        base + self.kind.extra_delay()
    }

    /// What sending a no-reply telegram costs the host.
    pub fn send_cost(&mut self) -> Duration {
        match self.kind.transport() {
            Transport::None => Duration::ZERO,
            Transport::Usb => self.uniform_us(200, 500),
            Transport::Bluetooth => self.uniform_us(5_000, 7_000),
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

    /// True when the link is gone at `since_open`. `first_link` says whether this is the
    /// run's first link or none before it was disconnected: a plain `disconnect@MS` fires
    /// there only, `disconnect@MS/every` on every link.
    pub fn disconnected(&self, since_open: Duration, first_link: bool) -> bool {
        self.faults.iter().any(|f| {
            matches!(f, Fault::DisconnectAt { at, every } if since_open >= *at && (first_link || *every))
        })
    }

    /// When the wheels stall (`stall@MS`, the earliest if several), as time since the link
    /// opened.
    pub fn stall_at(&self) -> Option<Duration> {
        self.faults
            .iter()
            .filter_map(|f| match f {
                Fault::Stall { at } => Some(*at),
                _ => None,
            })
            .min()
    }

    /// True when the plan has the `battery-drain` fault.
    pub fn drains_battery(&self) -> bool {
        self.faults.contains(&Fault::BatteryDrain)
    }

    /// True when the plan has the `drop-back-to-back` fault.
    pub fn drops_back_to_back(&self) -> bool {
        self.faults.contains(&Fault::DropBackToBack)
    }

    /// The reply faults naming exchange `n`, for a warning when `n` is a no-reply telegram.
    pub fn reply_faults_on(&self, n: u64) -> Vec<&Fault> {
        self.faults
            .iter()
            .filter(|f| f.reply_exchange() == Some(n))
            .collect()
    }

    /// Warn (once per exchange) when a reply fault names exchange `n` and `telegram` asks for
    /// no reply: the fault cannot act, and saying nothing would leave the user believing it
    /// was tested.
    pub fn warn_if_inapplicable(&self, n: u64, telegram: &[u8]) {
        if matches!(telegram.first(), Some(0x00) | Some(0x01)) {
            return;
        }
        for f in self.reply_faults_on(n) {
            tracing::warn!(
                "fault {f} does nothing: exchange {n} is a no-reply telegram (type {:#04x}, opcode {:#04x}); \
                 pick an exchange that has a reply (see the trace's exchange records)",
                telegram.first().copied().unwrap_or(0),
                telegram.get(1).copied().unwrap_or(0),
            );
        }
    }

    /// Apply the faults for exchange `n` to its reply (corrupting bytes in place).
    pub fn on_reply(&self, n: u64, reply: &mut [u8]) -> ReplyFate {
        let mut extra = Duration::ZERO;
        for f in &self.faults {
            match f {
                Fault::DropReply { exchange } if *exchange == n => return ReplyFate::Drop,
                Fault::Delay { exchange, by } if *exchange == n => {
                    // Said as it happens: a reply delayed past the timeout leaves the caller
                    // waiting inside the exchange, and this line is how one can tell.
                    tracing::warn!("injected fault {f}: the reply to exchange {n} is held back");
                    extra += *by;
                }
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
            "stall@30000",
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
        assert!(!plan.disconnected(Duration::from_millis(4999), true));
        assert!(plan.disconnected(Duration::from_millis(5000), true));
        // Once per run: a reopened link is not disconnected again.
        assert!(!plan.disconnected(Duration::from_millis(9000), false));
        let every = FaultPlan::new(&["disconnect@5000/every".parse().unwrap()]);
        assert!(every.disconnected(Duration::from_millis(5000), false));
        assert_eq!(plan.stall_at(), None);
        let stalls = FaultPlan::new(&["stall@900".parse().unwrap(), "stall@300".parse().unwrap()]);
        assert_eq!(stalls.stall_at(), Some(Duration::from_millis(300)));
    }

    #[test]
    fn link_models_with_an_extra_delay_parse_and_add_it_each_way() {
        let k: LinkModelKind = "bluetooth+40ms".parse().unwrap();
        assert_eq!(k.transport(), Transport::Bluetooth);
        assert_eq!(k.extra_delay(), Duration::from_millis(40));
        assert_eq!(k.to_string(), "bluetooth+40ms");
        assert_eq!(LinkModelKind::Bluetooth.to_string(), "bluetooth");
        assert_eq!(
            "bt".parse::<LinkModelKind>().unwrap(),
            LinkModelKind::Bluetooth
        );
        for bad in [
            "bluetooth+40",
            "bluetooth+x ms",
            "wifi+1ms",
            "usb+-1ms",
            "none+70000ms",
        ] {
            assert!(bad.parse::<LinkModelKind>().is_err(), "{bad}");
        }
        let json = serde_json::to_string(&k).unwrap();
        assert_eq!(json, "\"bluetooth+40ms\"");
        assert_eq!(serde_json::from_str::<LinkModelKind>(&json).unwrap(), k);
        let mut plain = LinkModel::new(LinkModelKind::Bluetooth, 3);
        let mut slow = LinkModel::new(k, 3);
        // Same seed, same jitter: exactly the extra delay apart, each way; sends cost the same.
        assert_eq!(
            slow.request_delay() - plain.request_delay(),
            Duration::from_millis(40)
        );
        assert_eq!(
            slow.reply_delay() - plain.reply_delay(),
            Duration::from_millis(40)
        );
        assert_eq!(slow.send_cost(), plain.send_cost());
        let usb: LinkModelKind = "none+10ms".parse().unwrap();
        let mut n = LinkModel::new(usb, 1);
        assert_eq!(
            n.request_delay() + n.reply_delay(),
            Duration::from_millis(20)
        );
    }

    #[test]
    fn new_fault_spellings_round_trip_and_say_what_they_name() {
        for s in ["disconnect@5000/every", "drop-back-to-back"] {
            let f: Fault = s.parse().unwrap();
            assert_eq!(f.to_string(), s);
        }
        assert!("disconnect@5000/often".parse::<Fault>().is_err());
        let plan = FaultPlan::new(&[
            "drop-reply@3".parse().unwrap(),
            "drop-back-to-back".parse().unwrap(),
        ]);
        assert!(plan.drops_back_to_back());
        assert_eq!(plan.reply_faults_on(3).len(), 1);
        assert!(plan.reply_faults_on(4).is_empty());
    }

    #[test]
    fn the_shared_state_counts_and_remembers_a_disconnect() {
        let a = std::sync::atomic::AtomicU64::new(0);
        let s = SharedFaultState(&a);
        assert_eq!(s.count(1), 1);
        assert_eq!(s.count(3), 2);
        assert!(!s.disconnect_fired());
        s.mark_disconnected();
        assert!(s.disconnect_fired());
        assert_eq!(s.count(1), 5, "the flag does not disturb the count");
        assert_eq!(s.exchanges(), 5);
    }
}
