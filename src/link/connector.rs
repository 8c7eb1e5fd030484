//! Connectors, in the probe-rs manner: one object per back-end that opens its link, reopens it
//! after a loss so that it continues where the lost one stopped, and answers what the run
//! needs to know about the back-end (can it run on simulated time? does it know the robot's
//! true pose? which timing model does it imitate?). The run loop holds a `Box<dyn Connector>`
//! and never names a back-end; what a reopened link continues (the sim link's exchange count,
//! the replay position) is the connector's state, not a process-global one.
//!
//! Key items: [`Connector`], [`connector()`].

use std::path::PathBuf;

use super::{bluetooth, replay, sim, usb, Link, LinkError, LinkKind, LinkSelector, OpenOptions};

/// Opens (and reopens) one back-end's link and answers questions about it.
pub trait Connector: Send {
    /// Open the link, or open it again after a loss. `seed` seeds whatever is random behind
    /// the link (a reopened sim link gets a new one, as the run's step has moved on).
    fn open(&mut self, seed: u64) -> Result<Box<dyn Link>, LinkError>;

    /// The transport kind of the links it opens.
    fn kind(&self) -> LinkKind;

    /// True when its links can run on a virtual clock (`--speed max`): nothing behind them
    /// runs in real time.
    fn supports_virtual_time(&self) -> bool {
        false
    }

    /// True when a step lost to a kill can be made again exactly by resuming from an earlier
    /// checkpoint: on a virtual clock nothing behind the link happens in the real world (the
    /// virtual brick, a replay), so at `--speed max` the run may checkpoint every so many
    /// steps or so much wall time instead of after every step. False for a robot, whose lost
    /// steps were driven and are gone.
    fn remakes_lost_steps(&self) -> bool {
        false
    }

    /// The link timing the back-end imitates, for the trace header (`none`, `usb`,
    /// `bluetooth`); `None` for real transports and replays.
    fn link_model(&self) -> Option<String> {
        None
    }

    /// The robot's true pose `[x_cm, y_cm, heading_rad]` behind `link` (one this connector
    /// opened), when the back-end knows it (the sim's world); `None` otherwise.
    fn true_pose(&self, link: &mut dyn Link) -> Option<[f64; 3]> {
        let _ = link;
        None
    }

    /// The latest sense-to-act gap as the brick behind `link` measured it on its own clock
    /// (the virtual brick; `None` where only the host's estimate exists).
    fn sense_to_act(&self, link: &mut dyn Link) -> Option<std::time::Duration> {
        let _ = link;
        None
    }

    /// The config edits and exploit toggles a recording behind this connector holds, for the
    /// run to make again at the same steps (`None`: a live brick, changed by its user).
    fn recorded_changes(&self) -> Option<crate::trace::RecordedChanges> {
        None
    }
}

/// The connector for a selector. Nothing is opened yet.
pub fn connector(selector: &LinkSelector, opts: &OpenOptions) -> Box<dyn Connector> {
    match selector {
        LinkSelector::Usb { serial } => Box::new(UsbConnector {
            serial: serial.clone(),
            opts: opts.clone(),
        }),
        LinkSelector::Bluetooth { path } => Box::new(BluetoothConnector {
            path: path.clone(),
            opts: opts.clone(),
        }),
        LinkSelector::Sim { world } => Box::new(sim::SimConnector::new(world.as_deref(), opts)),
        LinkSelector::Replay { file } => Box::new(replay::ReplayConnector::new(file, opts)),
    }
}

/// A USB brick: every opening finds the device again.
struct UsbConnector {
    serial: Option<String>,
    opts: OpenOptions,
}

impl Connector for UsbConnector {
    fn open(&mut self, _seed: u64) -> Result<Box<dyn Link>, LinkError> {
        usb::open(self.serial.as_deref(), &self.opts)
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Usb
    }
}

/// A Bluetooth (serial device) brick: every opening opens the device file again.
struct BluetoothConnector {
    path: PathBuf,
    opts: OpenOptions,
}

impl Connector for BluetoothConnector {
    fn open(&mut self, _seed: u64) -> Result<Box<dyn Link>, LinkError> {
        bluetooth::open(&self.path, &self.opts)
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Bluetooth
    }
}
