//! The run loop's pure parts: its vocabulary ([`types`], [`Control`]), the step schedule
//! ([`schedule`]) and the health checks ([`step::health`]). Plain arithmetic on instants of
//! the run's clock, passed in; the loop, its driver and its outputs are in nxt-learn's `run`,
//! which re-exports these under the same paths.

pub mod controls;
pub mod schedule;
pub mod step;
pub mod types;

pub use controls::Control;
