//! The learning run: the deadline-based 250 ms loop that drives the brick, asks the task for
//! state and reward, updates the agent, and records everything; with live tuning, keyboard
//! controls, safety on every way out, the robot's health (battery, stuck wheels), checkpoints
//! and resume (checked first by `resume_check`).
//!
//! The loop is split the sans-IO way. [`step::StepMachine`] (the pure core's, re-exported)
//! makes every decision (the schedule of [`schedule`], learning, pause, exploit, config
//! edits, reconnection, the end) and does no I/O; the driver carries out its actions on the brick and hands its
//! [`events::RunEvent`]s to subscribers ([`observer::RunObserver`]): the run directory
//! ([`recorder`]), the terminal ([`console`]) and whatever a caller adds through
//! [`learn_observed`] / [`resume_observed`]. Links are opened through a
//! [`crate::link::Connector`], so nothing here names a back-end. An agent outside the loop
//! (the Python environment, `python/`) chooses the actions through [`Hooks::choose`]: the
//! machine then asks for each step's action ([`Action::Choose`]) instead of its own agent.
//!
//! It leaves bytes to [`crate::link`], typed brick operations (and the brick-side safety tacho
//! limit) to [`crate::brick`], states, rewards and learning to [`nxt_core::task`] and
//! [`nxt_core::learn`], and the trace format to [`crate::trace`]. Other submodules:
//! [`checkpoint`] (atomic `checkpoint.json`), [`outputs`] (run-directory files), [`status`]
//! (live status and timing statistics), [`watch`] (config file watching), [`controls`]
//! (keyboard and signals), [`shared`] (one agent for the runs of a fleet, taken in turns).

pub mod checkpoint;
pub(crate) mod console;
pub mod controls;
mod driver;
pub(crate) mod events;
pub(crate) mod fleet_file;
pub(crate) mod fleet_sessions;
pub(crate) mod lock;
pub(crate) mod observer;
pub mod outputs;
pub(crate) mod recorder;
pub mod replay;
mod resume_check;
pub use nxt_core::run::schedule;
pub(crate) mod seat;
mod session;
pub(crate) mod shared;
pub(crate) mod status;
pub use nxt_core::run::step;
mod types;
pub(crate) mod watch;

pub use driver::{Choice, Hooks, Observers};
pub use events::{RunEvent, StepReport};
pub use nxt_core::run::RunView;
pub use observer::{ObserverError, RunObserver};
pub use outputs::config_versions;
pub use session::{checkpoint_port, learn, learn_observed, resume, resume_observed};
pub use status::StatusMode;
pub use step::{Action, StepMachine, StepSettings};
pub use types::{error_chain, with_causes};
pub use types::{
    EditError, ExitReason, HealthSettings, HealthSummary, Mode, Reconnect, RunConfig, RunError,
    RunSummary, Speed, Watch, BATTERY_EVERY, BATTERY_FLOOR_MV, LOW_BATTERY_MV, STUCK_STEPS,
};
