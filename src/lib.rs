//! nxt-learn: teach a LEGO Mindstorms NXT robot to wander and avoid obstacles by tabular
//! Q-learning, run on the PC and driven through the NXT direct-command protocol.
//!
//! Data flows one way and a lower layer never reaches up:
//! [`link`] (bytes) → [`brick`] (typed sensor/motor operations) → [`task`] (state, action,
//! reward) → [`learn`] (the agent) → [`run`] (the 250 ms loop, recording, controls).
//! [`sim`] is the virtual brick and its 2D world, reachable as a link; [`trace`] is the
//! recording format and the replay link's source; [`model`] and [`sweep`] learn offline;
//! [`study`] measures how well an agent learns over many seeds. The command line (its
//! parsing, the commands and the benchmarks' tables) is the binary's, not this library's.
//! The byte-level protocol is the sans-IO crate [`nxt_protocol`].
//!
//! The names a program needs to run the loop are re-exported here, below; the modules hold
//! the rest of each layer. To learn on the virtual brick and read what was learned:
//!
//! ```no_run
//! use nxt_learn::{learn, Hooks, LinkSelector, RunConfig, Speed};
//!
//! let mut cfg = RunConfig::new("wander1", LinkSelector::Sim { world: None });
//! cfg.speed = Speed::Max;
//! cfg.steps = Some(500);
//! let summary = learn(cfg, Hooks::default())?;
//! println!("{}: policy {:?}", summary.run_dir.display(), summary.policy);
//! # Ok::<(), nxt_learn::RunError>(())
//! ```

// What is public is the API: an item only the crate uses says so (`pub(crate)`).
#![warn(unreachable_pub)]

pub mod brick;
pub mod clock;
pub use nxt_common::configs;
pub mod dashboard;
pub mod fleet;
pub use nxt_common::fmath;
pub use nxt_core::learn;
pub mod link;
pub mod model;
pub mod pipeline;
pub mod progress;
pub mod report;
pub use nxt_sim::robot;
pub mod run;
pub mod sim;
pub mod study;
pub use nxt_common::stats;
pub mod sweep;
pub use nxt_core::task;
pub mod trace;

pub use brick::{Brick, BrickError, BrickOptions, Observation};
pub use dashboard::Dashboard;
pub use fleet::{FleetOptions, FleetOutcome};
pub use learn::Agent;
pub use link::{Connector, Link, LinkError, LinkSelector};
pub use run::{
    learn, learn_observed, resume, resume_observed, ExitReason, Hooks, Mode, ObserverError,
    RunConfig, RunError, RunEvent, RunObserver, RunSummary, Speed, StepReport,
};
pub use task::Task;
pub use trace::{read_run, read_trace, Trace, TraceWriter};

pub use trace::VERSION;
