//! The pure parts of the step machine: the robot's health checks ([`health`]). The machine
//! itself is in nxt-learn's `run::step`, which re-exports these.

pub mod health;

pub use health::Health;
