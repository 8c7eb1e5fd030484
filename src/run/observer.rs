//! The [`RunObserver`] interface every subscriber of a run implements: the run directory's
//! files, the status line, and whatever comes later, such as a live dashboard. Subscribers see
//! each event together with a read-only [`RunView`] of the machine, so they can read the
//! agent's tables, the task and the counters at that moment without the events copying them,
//! and without reaching what drives the run.

use super::events::RunEvent;
use super::outputs::OutputError;
#[cfg(doc)]
use super::types::ExitReason;
use super::types::RunSummary;
use super::RunView;
use crate::trace::TraceError;

/// A subscriber to a run's events. Returning `Err` from a [`RunEvent::Step`] or
/// [`RunEvent::Policy`] ends the run with [`ExitReason::OutputFailed`] (a run that cannot
/// record stops); for other events subscribers report their own problems and return `Ok`.
pub trait RunObserver {
    /// Called for every event, in order, with the run as it is after the event.
    fn on_event(&mut self, ev: &RunEvent, run: RunView<'_>) -> Result<(), ObserverError>;

    /// Called once the run is over and its outputs are saved, with what they say. The
    /// machine emits no event for it: the summary is the driver's, made after the machine's
    /// last event ([`RunEvent::Exit`]).
    fn on_finish(&mut self, _summary: &RunSummary) {}
}

/// Why a subscriber could not take an event it must record. Its message is what
/// [`ExitReason::OutputFailed`] says.
#[derive(Debug, thiserror::Error)]
pub enum ObserverError {
    /// A file of the run directory (`steps.csv`, `policy.csv`) could not be written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The trace could not be written.
    #[error("trace: {0}")]
    Trace(#[source] TraceError),
    /// Another subscriber's own failure (one outside this crate, such as a binding's).
    #[error("{name}: {source}")]
    Other {
        /// The subscriber, as a user would know it.
        name: String,
        /// What went wrong.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}
