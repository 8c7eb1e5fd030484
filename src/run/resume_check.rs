//! What `--resume` checks before it continues a run: that the checkpoint holds together
//! ([`load_checked`]: its config loads, its agent's tables fit that config, its step is within
//! its total, its numbers are finite).
//!
//! It only reads, and runs before the run directory is locked, so a damaged checkpoint leaves
//! the directory exactly as it was.

use std::path::Path;

use super::checkpoint::{Checkpoint, CheckpointError};
use super::types::RunError;
use crate::configs::ConfigSource;
use crate::learn::Agent;
use crate::task::Task;

/// Read `run_dir/checkpoint.json` and check that its parts fit together; returns it with the
/// task its `config_text` describes. Every refusal names the field.
pub(super) fn load_checked(run_dir: &Path) -> Result<(Checkpoint<Agent>, Task), RunError> {
    let cp: Checkpoint<Agent> = Checkpoint::load(run_dir)?;
    let invalid = |message: String| CheckpointError::Invalid {
        path: Checkpoint::<Agent>::path_in(run_dir).display().to_string(),
        message,
    };
    let src = ConfigSource {
        origin: format!("config_text (as of config v{})", cp.config_version),
        path: cp.config_path.clone(),
        text: cp.config_text.clone(),
    };
    let task = Task::from_source(&src).map_err(|e| invalid(format!("{e}")))?;
    let (ns, na) = (cp.agent.n_states(), cp.agent.n_actions());
    if (task.n_states(), task.n_actions()) != (ns, na) {
        return Err(invalid(format!(
            "config_text describes {} states × {} actions, but the agent's tables are {ns} × {na} (agent.n_states, agent.n_actions): the two do not belong together",
            task.n_states(),
            task.n_actions()
        ))
        .into());
    }
    if cp.step > cp.total_steps {
        return Err(invalid(format!(
            "step {} is past total_steps {}: a run never gets beyond its total",
            cp.step, cp.total_steps
        ))
        .into());
    }
    if cp.config_version == 0 {
        return Err(invalid("config_version is 0: versions count from 1".into()).into());
    }
    Ok((cp, task))
}
