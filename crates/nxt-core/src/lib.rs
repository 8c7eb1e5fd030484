//! The learning core of nxt-learn, without I/O: [`task`] says what a state, an action and a
//! reward are (read from a config file), [`learn`] holds the tabular agents that learn a task
//! from state indices and rewards, and [`run`] the run loop's pure parts: the step machine that
//! makes every decision of a run, the events it emits, the step schedule, the health checks.
//! Everything here is plain data and arithmetic on a seeded RNG: time is passed in, nothing
//! sleeps or reads a clock, and the only file it reads is a task config asked for by name or
//! path.
//!
//! It must not depend on a runtime, a terminal, a serial port, USB or a file watcher (no tokio,
//! crossterm, serialport, rusb, notify, axum): `tests/layers.rs` holds that, and this crate's
//! `clippy.toml` refuses a clock read or a sleep. The brick, the links and the real-time loop
//! around it (the driver of the step machine) are in the nxt-learn crate, which re-exports
//! these modules (`nxt_learn::task`, `nxt_learn::run::step`).

// What is public is the API: an item only the crate uses says so (`pub(crate)`).
#![warn(unreachable_pub)]

// The modules name them `crate::configs` and `crate::fmath`, as in the nxt-learn crate.
use nxt_common::{configs, fmath, stats};

pub mod learn;
pub mod run;
pub mod task;
