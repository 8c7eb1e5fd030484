//! The terminal as a subscriber: [`Console`] shows the live status line (or JSON lines), the
//! run's messages (pause, exploit, config edits, reconnections), the overrun and config
//! warnings, and the final summary.

use super::events::RunEvent;
use super::observer::{ObserverError, RunObserver};
use super::status::{StatusMode, StatusOutput, StepStatus};
use super::types::RunSummary;
use super::RunView;

/// Writes the run's progress to the terminal (see the module doc).
#[derive(Debug)]
pub(crate) struct Console {
    status: StatusOutput,
}

impl Console {
    /// Show progress in `mode`.
    pub(crate) fn new(mode: StatusMode) -> Self {
        Self {
            status: StatusOutput::new(mode),
        }
    }

    /// A message between status lines.
    pub(crate) fn message(&mut self, text: &str) {
        self.status.message(text);
    }
}

impl RunObserver for Console {
    fn on_event(&mut self, ev: &RunEvent, run: RunView<'_>) -> Result<(), ObserverError> {
        match ev {
            // The status is built only for a step that shows: at max speed most do not.
            RunEvent::Step(r) if !self.status.wants(r.step, r.total) => {}
            RunEvent::Step(r) => {
                let st = StepStatus::from(&**r);
                if let Err(e) = self.status.step(&st) {
                    if e.kind() == std::io::ErrorKind::BrokenPipe {
                        self.status = StatusOutput::new(StatusMode::Quiet);
                    }
                }
            }
            RunEvent::Overrun {
                step,
                late,
                observe,
                period,
                overruns,
                warn: true,
            } => {
                self.status.clear_line();
                tracing::warn!(
                    "step {step} ended {:.1} ms late: the link cannot sustain {} ms steps (observation took {:.1} ms; {overruns} overruns so far)",
                    late.as_secs_f64() * 1e3,
                    period.as_millis(),
                    observe.as_secs_f64() * 1e3,
                );
            }
            RunEvent::ConfigApplied {
                step,
                version,
                changes,
                while_stopped: true,
                ..
            } => {
                // Always said: the person may not remember the edit, and it changes the run.
                self.status.clear_line();
                let file = run
                    .settings()
                    .config_path
                    .as_ref()
                    .map_or_else(|| "the config".to_string(), |p| p.display().to_string());
                tracing::warn!(
                    "{file} was edited while the run was stopped: config v{version} applies from step {step}: {}",
                    changes.join(", ")
                );
            }
            RunEvent::ConfigApplied {
                step,
                version,
                changes,
                ..
            } => {
                let msg = format!("config v{version} at step {step}: {}", changes.join(", "));
                // Shown once: as a log line with -v (or with --quiet, as the rejection of an edit
                // is), otherwise as a status message.
                if tracing::enabled!(tracing::Level::INFO) {
                    self.status.clear_line();
                    tracing::info!("{msg}");
                } else if self.status.is_quiet() {
                    tracing::warn!("{msg}");
                } else {
                    self.status.message(&msg);
                }
            }
            RunEvent::ConfigRejected { step, version, why } => {
                self.status.clear_line();
                tracing::warn!("config edit rejected at step {step} (keeping v{version}): {why}");
            }
            RunEvent::Paused { step } => self
                .status
                .message(&format!("step {step}: paused, motors off (space resumes)")),
            RunEvent::Resumed { step } => self.status.message(&format!("step {step}: resumed")),
            RunEvent::Exploit { step, on } => self.status.message(&format!(
                "step {step}: {}",
                if *on {
                    "exploiting the learned policy (learning paused; e to resume)"
                } else {
                    "learning again"
                }
            )),
            RunEvent::Reconnected { step, detail } => self
                .status
                .message(&format!("step {step}: link back ({detail})")),
            RunEvent::Battery {
                step,
                mv,
                stop,
                warn,
                ..
            } if *stop || *warn => {
                self.status.clear_line();
                let limits = run.health().settings();
                if *stop {
                    let floor = limits.battery_floor_mv;
                    tracing::warn!(
                        "step {step}: battery at {mv} mV, under the floor of {floor} mV: stopping"
                    );
                } else {
                    let low = limits.battery_low_mv;
                    tracing::warn!(
                        "step {step}: battery at {mv} mV (under {low} mV): motors will be weak and rewards lower; charge or swap the batteries"
                    );
                }
            }
            RunEvent::Stuck { step, detail } => {
                self.status.clear_line();
                tracing::warn!("step {step}: robot stuck: {detail}; stopping");
            }
            RunEvent::Exit { .. } => self.status.finish(),
            RunEvent::Overrun { .. }
            | RunEvent::Battery { .. }
            | RunEvent::Policy { .. }
            | RunEvent::Boundary { .. }
            | RunEvent::CheckpointDue { .. } => {}
        }
        Ok(())
    }

    fn on_finish(&mut self, summary: &RunSummary) {
        if let Err(e) = self.status.summary(summary) {
            tracing::debug!("cannot print the summary: {e}");
        }
    }
}
