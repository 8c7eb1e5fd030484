//! The run loop's pure parts: the step machine ([`step::StepMachine`], which makes every
//! decision of a run and does no I/O), the events it emits ([`events`]), its vocabulary
//! ([`types`], [`Control`]), the step schedule ([`schedule`]), the timing statistics
//! ([`timing`]), the health checks ([`step::health`]) and the read-only window its subscribers
//! get with each event ([`view::RunView`]). Plain arithmetic on instants of the
//! run's clock, passed in; the driver that carries out the machine's actions on a brick, and
//! the outputs that subscribe to its events, are in nxt-learn's `run`, which re-exports these
//! under the same paths.

pub mod controls;
pub mod events;
pub mod schedule;
pub mod step;
pub mod timing;
pub mod types;
pub mod view;

pub use controls::Control;
pub use view::RunView;
