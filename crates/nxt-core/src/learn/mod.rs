//! The learning core: a tabular Q-learning (or SARSA) agent with the thesis's update and
//! tie rules, exploration strategies, NXT fixed-point emulation and a convergence tracker.
//!
//! Pure: state indices and rewards in, actions out, a seeded ChaCha8 RNG, no clock and no I/O.
//! What a state or reward *means* is the task's business ([`crate::task`]); the 250 ms loop,
//! checkpoint files and live tuning belong to nxt-learn's `run`. Key type: [`Agent`].

mod agent;
mod exact;
pub mod fixed;
mod model_based;

pub use crate::task::params::{
    AgentKind, Arithmetic, ArithmeticParseError, Exploration, LearningParams, Schedule, UpdateRule,
};
pub use crate::task::OptimalSet;
pub use agent::{Agent, AgentStateError, Convergence};
