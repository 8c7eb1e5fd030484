//! What `--resume` checks before it continues a run: that the checkpoint holds together
//! ([`load_checked`]: its config loads, its agent's tables fit that config, its step is within
//! its total, its numbers are finite), and whether the watched config file was edited while
//! the run was stopped ([`edit_while_stopped`]: applied as a new config version if it is a
//! valid live edit, refused with the difference named if it changes the layout).
//!
//! Both only read. [`load_checked`] runs before the run directory is locked, so a damaged
//! checkpoint leaves the directory exactly as it was; the edit check runs after the lock (a
//! running process may still apply or reject that edit itself) and before anything is
//! written.

use std::path::Path;

use super::checkpoint::{Checkpoint, CheckpointError};
use super::outputs::RunFiles;
use super::types::{EditError, RunError};
use nxt_common::configs::ConfigSource;
use nxt_core::learn::Agent;
use nxt_core::task::Task;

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
    if cp.total_steps > nxt_core::task::MAX_STEPS {
        return Err(invalid(format!(
            "total_steps {} is beyond the most a run may have ({})",
            cp.total_steps,
            nxt_core::task::MAX_STEPS
        ))
        .into());
    }
    if cp.config_version == 0 {
        return Err(invalid("config_version is 0: versions count from 1".into()).into());
    }
    Ok((cp, task))
}

/// The watched config file's text when it differs from the checkpoint's and is a valid live
/// edit of `task` (the checkpoint's): the resumed run applies it as the next config version.
/// `None` when the run watches no file, the file is unchanged, or it cannot be read (then the
/// checkpoint's config goes on, with a warning). An edit that does not load, or that changes
/// the states or actions, is refused: the Q-table would not fit it.
pub(super) fn edit_while_stopped(
    run_dir: &Path,
    cp: &Checkpoint<Agent>,
    task: &Task,
    agent: Option<nxt_core::learn::AgentKind>,
) -> Result<Option<String>, RunError> {
    let Some(path) = cp.config_path.as_ref() else {
        return Ok(None);
    };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => {
            tracing::warn!(
                "cannot read the run's config file {}: {e}; resuming with the checkpoint's config v{}",
                path.display(),
                cp.config_version
            );
            return Ok(None);
        }
    };
    if text == cp.config_text {
        return Ok(None);
    }
    let kept = RunFiles(run_dir).config(cp.config_version);
    let put_back = format!(
        "put back the run's config v{} ({}) to resume, or start a new run with the edited file",
        cp.config_version,
        kept.display()
    );
    let src = ConfigSource {
        origin: path.display().to_string(),
        path: Some(path.clone()),
        text: text.clone(),
    };
    let newer = Task::from_source(&src)
        .map_err(EditError::from)
        .and_then(|t| Ok(t.with_agent(agent)?))
        .map_err(|why| RunError::EditedConfig {
            path: path.clone(),
            why: Box::new(why),
            put_back: put_back.clone(),
        })?;
    let changes = task.diff(&newer).map_err(|e| {
        RunError::Usage(format!(
            "{} was edited while the run was stopped, and the edit changes the task's {} ({}): the checkpoint's Q-table does not fit it; {put_back}",
            path.display(),
            e.what,
            e.detail
        ))
    })?;
    let fixed = nxt_core::task::fixed_per_run(&changes);
    if !fixed.is_empty() {
        return Err(RunError::Usage(format!(
            "{} was edited while the run was stopped, and the edit changes {}: a run keeps the name, world and steps it started with (its total changes with --steps N); {put_back}",
            path.display(),
            fixed.join(", ")
        )));
    }
    Ok(Some(text))
}
