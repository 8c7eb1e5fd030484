//! One module per subcommand: its clap `Args` (doc comments are the help text) and a `run`
//! that turns them into library objects and does the work. Setup hints for people live here,
//! not in the library.

pub mod bench;
pub mod collect;
pub mod dashboard;
pub mod doctor;
pub mod exploit;
pub mod learn;
pub mod list;
pub mod model;
pub mod ranges;
pub mod relearn;
pub mod report;
pub mod sim;
pub mod sweep;
pub mod virtual_brick;
