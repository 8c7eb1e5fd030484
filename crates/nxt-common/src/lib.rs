//! The leaf vocabulary every other nxt-learn crate may use, and that uses none of them:
//! [`configs`] finds a configuration by name or path (the shipped files are compiled in) and
//! reports a bad one as `file:line:column`; [`fmath`] gives the transcendental functions with
//! the same bits on every platform, so a seeded run learns the same Q-table everywhere; [`stats`]
//! the percentiles, histograms and intervals that timing summaries and benchmarks report;
//! [`observation`] what one reading of the robot's sensors saw, the brick's answer to the run;
//! [`link_kind`] which transport a link is, which the trace format records.

pub mod configs;
pub mod fmath;
pub mod link_kind;
pub mod observation;
pub mod stats;
