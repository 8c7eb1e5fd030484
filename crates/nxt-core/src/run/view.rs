//! What a subscriber of a run may read besides the event itself: [`RunView`], a read-only
//! window on the step machine. The run's files need the agent's tables, the task and the
//! counters at the moment of an event; the window gives those and nothing that drives the
//! run, so a subscriber cannot come to depend on the machine's phases or inputs.

use super::step::{Health, StepMachine, StepSettings};
use super::timing::Timing;
use crate::learn::Agent;
use crate::task::Task;

/// A read-only view of a run at one moment, handed to every subscriber with each event.
#[derive(Clone, Copy)]
pub struct RunView<'a> {
    machine: &'a StepMachine,
}

impl StepMachine {
    /// This machine as its subscribers see it.
    pub fn view(&self) -> RunView<'_> {
        RunView { machine: self }
    }
}

impl<'a> RunView<'a> {
    /// The task in force (a config edit may have changed it).
    pub fn task(&self) -> &'a Task {
        self.machine.task()
    }
    /// The agent, with its tables as they are after the event.
    pub fn agent(&self) -> &'a Agent {
        self.machine.agent()
    }
    /// The text of the config in force.
    pub fn config_text(&self) -> &'a str {
        self.machine.config_text()
    }
    /// Steps done, earlier segments of a resumed run included.
    pub fn step(&self) -> u64 {
        self.machine.step()
    }
    /// The settings the run was built with (mode, planned steps, where the segment starts).
    pub fn settings(&self) -> &'a StepSettings {
        self.machine.settings()
    }
    /// The config version in force.
    pub fn config_version(&self) -> u32 {
        self.machine.config_version()
    }
    /// Config edits rejected so far.
    pub fn config_rejected(&self) -> u32 {
        self.machine.config_rejected()
    }
    /// Reconnections so far.
    pub fn reconnects(&self) -> u32 {
        self.machine.reconnects()
    }
    /// Battery readings and the stuck-wheel check so far.
    pub fn health(&self) -> &'a Health {
        self.machine.health()
    }
    /// Step timing so far.
    pub fn timing(&self) -> &'a Timing {
        self.machine.timing()
    }
    /// Mean reward over the last 100 steps.
    pub fn avg_reward(&self) -> f64 {
        self.machine.avg_reward()
    }
    /// Mean reward over this segment.
    pub fn mean_reward(&self) -> f64 {
        self.machine.mean_reward()
    }
}
