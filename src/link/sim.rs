//! The sim link: the in-process virtual brick behind the [`Link`] trait, with the link model's
//! timing applied on the caller's clock.
//!
//! Owns the lazy catch-up between the host's clock and the brick's passes: between exchanges
//! nothing runs; an exchange first runs the brick up to `clock.now()`, delivers the telegram
//! at now + the one-way delay, runs passes until the reply exists and then
//! `clock.sleep_until(reply time + return delay)`. A virtual clock jumps there, a wall clock
//! really waits, so the same code serves `--speed max`, tests and real time. No-reply
//! telegrams cost the send time only and are applied when the brick next runs.
//!
//! The interface the brick sees is Bluetooth when the link model is `bluetooth` and USB
//! otherwise, and the interface decides the READ IO MAP clamp: 119 bytes with bluetooth timing,
//! 55 with `none`/`usb` timing (like the real transports).
//!
//! [`SimConnector`] opens these links for a run: it owns the link model, the faults and the
//! count of exchanges made on every link it opened, so a reopened link keeps numbering its
//! exchange-numbered faults where the lost one stopped. [`virtual_brick`] reaches the brick
//! behind any link (tests, trajectory, fault injection).
//!
//! Faults come from [`SimLinkOptions::faults`]: a dropped (or too-late) reply waits the timeout and
//! fails with [`LinkError::Timeout`]; after a disconnect every exchange fails with
//! [`LinkError::Disconnected`]. The fault state that must survive the run loop's reconnect (the
//! exchange count, whether the once-per-run disconnect fired) lives in the shared
//! connector's shared exchange counter ([`SharedFaultState`]). Replies are matched to their
//! telegrams by the brick's telegram id, so a reply the brick's Bluetooth UART dropped (both
//! transmit slots busy, see [`crate::sim::firmware::bt_uart`]) is a timeout on that read and
//! never shifts a later reply into its place. Key type: [`SimLink`].

use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::Duration;

use super::{expects_reply, Connector, Link, LinkError, LinkKind, OpenOptions};
use crate::clock::SharedClock;
use crate::sim::firmware::bt_uart::BtUart;
use crate::sim::firmware::{Interface, Reply, SimError, SimOptions, VirtualBrick};
use crate::sim::link_model::{
    Fault, FaultPlan, LinkModel, LinkModelKind, ReplyFate, SharedFaultState, Transport,
    BACK_TO_BACK_HOLD,
};
use nxt_sim::robot::RobotConfig;

/// The world used when `--port sim` names none.
pub const DEFAULT_WORLD: &str = "scenario-a";

/// What the sim link imitates: the transport's timing and injected faults (`--link-model`,
/// `--fault`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimLinkOptions {
    /// Timing imitated by the sim link.
    pub link_model: LinkModelKind,
    /// Faults injected by the sim link.
    pub faults: Vec<Fault>,
}

impl SimLinkOptions {
    /// True when the brick is told to lose replies sent back to back (`--fault
    /// drop-back-to-back`), so a run picks the plan that survives it.
    pub fn drops_back_to_back(&self) -> bool {
        self.faults.contains(&Fault::DropBackToBack)
    }

    /// True when the link imitates Bluetooth timing (round trips of tens of ms), where a run
    /// pipelines its observation as it would on a probed Bluetooth brick.
    pub fn imitates_bluetooth(&self) -> bool {
        self.link_model.transport() == crate::sim::link_model::Transport::Bluetooth
    }
}

/// The virtual brick behind `link` (through any wrappers), when it is a sim link.
pub fn virtual_brick(link: &mut dyn Link) -> Option<&mut VirtualBrick> {
    link.as_any_mut()?
        .downcast_mut::<SimLink>()
        .map(SimLink::brick_mut)
}

/// Opens sim links on one world for a run (see the module doc).
#[derive(Debug)]
pub struct SimConnector {
    world: Option<String>,
    opts: OpenOptions,
    exchanges: Arc<AtomicU64>,
}

impl SimConnector {
    /// A connector for `world` (default `scenario-a`) with `opts`' clock, timeout and
    /// [`SimLinkOptions`].
    pub fn new(world: Option<&str>, opts: &OpenOptions) -> Self {
        Self {
            world: world.map(str::to_string),
            opts: opts.clone(),
            exchanges: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Exchanges made so far on every link this connector opened.
    pub fn exchanges(&self) -> u64 {
        SharedFaultState(&self.exchanges).exchanges()
    }
}

impl Connector for SimConnector {
    fn open(&mut self, seed: u64) -> Result<Box<dyn Link>, LinkError> {
        let mut opts = self.opts.clone();
        opts.seed = seed;
        let mut link = open_sim(self.world.as_deref(), &opts)?;
        link.exchanges = self.exchanges.clone();
        // A link opened after the once-per-run disconnect fired is the reconnect's.
        link.first_link = !SharedFaultState(&self.exchanges).disconnect_fired();
        Ok(Box::new(link))
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Sim
    }

    fn supports_virtual_time(&self) -> bool {
        true
    }

    fn remakes_lost_steps(&self) -> bool {
        // Seeded world, seeded link model: a resumed run simulates the lost steps again.
        true
    }

    fn link_model(&self) -> Option<String> {
        Some(self.opts.sim.link_model.to_string())
    }

    fn true_pose(&self, link: &mut dyn Link) -> Option<[f64; 3]> {
        virtual_brick(link).map(|vb| {
            let p = vb.world().pose();
            [p.x_cm, p.y_cm, p.heading_rad]
        })
    }

    fn sense_to_act(&self, link: &mut dyn Link) -> Option<std::time::Duration> {
        virtual_brick(link).and_then(|vb| vb.sense_to_act())
    }
}

/// Open the sim link on a world (default `scenario-a`) with the robot of `configs/robot.toml`.
pub fn open(world: Option<&str>, opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    Ok(Box::new(open_sim(world, opts)?))
}

fn open_sim(world: Option<&str>, opts: &OpenOptions) -> Result<SimLink, LinkError> {
    let robot = RobotConfig::load_default()
        .map_err(|e| LinkError::NotFound(format!("sim link: cannot load the robot: {e}")))?;
    let sim = SimOptions {
        world: world.unwrap_or(DEFAULT_WORLD).to_string(),
        robot,
        seed: opts.seed,
        ..SimOptions::default()
    };
    SimLink::new(sim, opts).map_err(|e| {
        LinkError::NotFound(format!(
            "sim link: {e} (try --port sim:scenario-a, sim:scenario-b, sim:scenario-c or sim:open)"
        ))
    })
}

/// A virtual brick reached through the link model on a shared clock.
#[derive(Debug)]
pub struct SimLink {
    brick: VirtualBrick,
    clock: SharedClock,
    model: LinkModel,
    faults: FaultPlan,
    iface: Interface,
    timeout: Duration,
    pipeline: bool,
    /// Clock time when the link opened: brick time 0.
    opened_at: Duration,
    /// Exchanges so far, numbering the exchange-numbered faults; shared with the
    /// [`SimConnector`] that opened the link and every other link it opened.
    exchanges: Arc<AtomicU64>,
    /// No once-per-run disconnect has fired before this link opened.
    first_link: bool,
    disconnected: bool,
    world: String,
}

impl SimLink {
    /// Build a brick from `opts` and put it behind the link options' clock, model and faults.
    pub fn new(opts: SimOptions, link_opts: &OpenOptions) -> Result<Self, SimError> {
        let world = opts.world.clone();
        let brick = VirtualBrick::new(opts)?;
        Ok(Self::with_brick(brick, &world, link_opts))
    }

    /// Put an existing brick (e.g. one whose robot a test placed) behind a link.
    pub fn with_brick(mut brick: VirtualBrick, world: &str, link_opts: &OpenOptions) -> Self {
        let iface = match link_opts.sim.link_model.transport() {
            Transport::Bluetooth => Interface::Bluetooth,
            _ => Interface::Usb,
        };
        let faults = FaultPlan::new(&link_opts.sim.faults);
        // Brick time 0 is when the link opened, the time the fault counts from.
        brick.jam_wheels_at(faults.stall_at());
        brick.set_battery_drain(faults.drains_battery());
        if faults.drops_back_to_back() {
            if iface == Interface::Bluetooth {
                brick.set_bt_uart(BtUart::held(BACK_TO_BACK_HOLD));
            } else {
                tracing::warn!(
                    "fault drop-back-to-back does nothing here: it acts on the brick's Bluetooth \
                     UART, and this sim link has {} timing (use --link-model bluetooth)",
                    link_opts.sim.link_model
                );
            }
        }
        Self {
            brick,
            clock: link_opts.clock.clone(),
            model: LinkModel::new(link_opts.sim.link_model, link_opts.seed),
            faults,
            first_link: true,
            iface,
            timeout: link_opts.timeout,
            pipeline: link_opts.pipeline.unwrap_or(true),
            opened_at: link_opts.clock.now(),
            exchanges: Arc::new(AtomicU64::new(0)),
            disconnected: false,
            world: world.to_string(),
        }
    }

    /// The interface the brick sees telegrams on (decides the READ IO MAP clamp).
    pub fn interface(&self) -> Interface {
        self.iface
    }

    /// The brick behind the link.
    pub fn brick(&self) -> &VirtualBrick {
        &self.brick
    }

    /// The brick behind the link, mutably (tests run it, place the robot, read motor state).
    pub fn brick_mut(&mut self) -> &mut VirtualBrick {
        &mut self.brick
    }

    /// Brick time now (clock time since the link opened).
    fn brick_now(&self) -> Duration {
        self.clock.now().saturating_sub(self.opened_at)
    }

    fn sleep_until_brick(&self, t: Duration) {
        self.clock.sleep_until(self.opened_at + t);
    }

    /// Count `k` exchanges, fail if the link is gone, and simulate up to now. Returns the
    /// first exchange's number.
    fn begin(&mut self, k: u64) -> Result<(u64, Duration), LinkError> {
        let shared = SharedFaultState(&self.exchanges);
        let n = shared.count(k);
        let now = self.brick_now();
        if self.disconnected || self.faults.disconnected(now, self.first_link) {
            if !self.disconnected {
                shared.mark_disconnected();
            }
            self.disconnected = true;
            return Err(LinkError::Disconnected(format!(
                "sim link to {} disconnected (injected fault); reopen the link",
                self.world
            )));
        }
        // Lazy catch-up: the world is simulated only when someone looks.
        if now >= self.brick.now() {
            self.brick.run_until(now);
        }
        Ok((n, now))
    }

    /// Run passes until every queued telegram has been served; collect the replies.
    fn serve_queue(&mut self) -> Vec<Reply> {
        while self.brick.pending(self.iface) > 0 {
            self.brick.run_pass();
        }
        let mut out = Vec::new();
        while let Some(r) = self.brick.poll_reply_full() {
            out.push(r);
        }
        out
    }

    fn timeout_error(&self, start: Duration, telegram: &[u8]) -> LinkError {
        self.sleep_until_brick(start + self.timeout);
        LinkError::Timeout {
            timeout: self.timeout,
            what: format!(
                "reply to opcode {:#04x} from the sim brick",
                telegram.get(1).copied().unwrap_or(0)
            ),
        }
    }

    /// Apply the fault plan and the return delay to one reply; `None` when it never arrives
    /// within the timeout (dropped, or delayed past it: a late reply is discarded).
    fn deliver(&mut self, n: u64, start: Duration, reply: Reply) -> Option<(Duration, Vec<u8>)> {
        let mut bytes = reply.bytes;
        match self.faults.on_reply(n, &mut bytes) {
            ReplyFate::Drop => None,
            ReplyFate::Deliver { extra } => {
                // The reply leaves at the end of the pass that produced it, later if it waited
                // in the UART's next slot behind an earlier reply.
                let at = reply.produced
                    + Duration::from_millis(1)
                    + reply.queued
                    + self.model.reply_delay()
                    + extra;
                (at <= start + self.timeout).then_some((at, bytes))
            }
        }
    }
}

impl Link for SimLink {
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        let (n, start) = self.begin(1)?;
        let sent = self.model.send_start(start);
        let arrive = self.model.arrival(sent);
        let id = self.brick.receive(arrive, self.iface, telegram.to_vec());
        if !expects_reply(telegram) {
            self.faults.warn_if_inapplicable(n, telegram);
            let cost = self.model.send_cost();
            self.sleep_until_brick(sent + cost);
            return Ok(None);
        }
        // Replies to earlier no-reply telegrams do not exist, so ours is the one with our id;
        // none means the brick ignored the telegram (too short, asleep) or dropped the reply.
        let Some(reply) = self.serve_queue().into_iter().find(|r| r.id == id) else {
            return Err(self.timeout_error(start, telegram));
        };
        match self.deliver(n, start, reply) {
            Some((at, reply)) => {
                self.sleep_until_brick(at);
                Ok(Some(reply))
            }
            None => Err(self.timeout_error(start, telegram)),
        }
    }

    /// All telegrams go out back to back and arrive together; the brick serves one per pass,
    /// so the cost is about one round trip plus (k − 1) ms.
    fn exchange_overlapped(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        if telegrams.is_empty() {
            return Ok(Vec::new());
        }
        let (n0, start) = self.begin(telegrams.len() as u64)?;
        let sent = self.model.send_start(start);
        let arrive = self.model.arrival(sent);
        let ids: Vec<u64> = telegrams
            .iter()
            .map(|t| self.brick.receive(arrive, self.iface, t.clone()))
            .collect();
        let mut replies = self.serve_queue();
        let mut out = Vec::with_capacity(telegrams.len());
        let mut last = sent + self.model.send_cost();
        for (i, t) in telegrams.iter().enumerate() {
            let n = n0 + i as u64;
            if !expects_reply(t) {
                self.faults.warn_if_inapplicable(n, t);
                out.push(None);
                continue;
            }
            // By id, not position: a dropped reply must not let the next one stand in for it.
            let Some(pos) = replies.iter().position(|r| r.id == ids[i]) else {
                return Err(self.timeout_error(start, t));
            };
            let reply = replies.swap_remove(pos);
            match self.deliver(n, start, reply) {
                Some((at, reply)) => {
                    last = last.max(at);
                    out.push(Some(reply));
                }
                None => return Err(self.timeout_error(start, t)),
            }
        }
        self.sleep_until_brick(last);
        Ok(out)
    }

    fn can_pipeline(&self) -> bool {
        self.pipeline
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Sim
    }

    fn request_jitter(&self) -> std::time::Duration {
        self.model.kind().request_jitter()
    }

    fn max_iomap_read(&self) -> u16 {
        // The brick clamps by the interface it serves, which follows the link model.
        u16::try_from(self.interface().max_iomap_read()).unwrap_or(55)
    }

    fn describe(&self) -> String {
        format!("sim {} ({} timing)", self.world, self.model.kind())
    }

    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        Some(self)
    }
}
