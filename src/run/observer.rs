//! The [`RunObserver`] interface every subscriber of a run implements: the run directory's
//! files, the status line, and whatever comes later, such as a live dashboard. Subscribers see
//! each event together with the machine, so they can read the agent's tables, the task and
//! the counters at that moment without the events copying them.

use super::events::RunEvent;
use super::step::StepMachine;
#[cfg(doc)]
use super::types::ExitReason;

/// A subscriber to a run's events. Returning `Err` from a [`RunEvent::Step`] or
/// [`RunEvent::Policy`] ends the run with [`ExitReason::OutputFailed`] (a run that cannot
/// record stops); for other events subscribers report their own problems and return `Ok`.
pub trait RunObserver {
    /// Called for every event, in order, with the machine as it is after the event.
    fn on_event(&mut self, ev: &RunEvent, run: &StepMachine) -> Result<(), String>;
}
