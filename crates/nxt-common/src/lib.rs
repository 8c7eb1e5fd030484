//! The leaf vocabulary every other nxt-learn crate may use, and that uses none of them:
//! [`configs`] finds a configuration by name or path (the shipped files are compiled in) and
//! reports a bad one as `file:line:column`; [`fmath`] gives the transcendental functions with
//! the same bits on every platform, so a seeded run learns the same Q-table everywhere.

pub mod configs;
pub mod fmath;
