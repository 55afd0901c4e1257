//! Changing a run's settings when it is resumed (`cilo train --resume DIR --iterations N --set
//! k=v`): extending it, or changing how it continues, never what it is.

use std::path::Path;

use super::state;
use super::trainer::{files, iterations_done, log_changes, open_run, write_text};
use super::TrainError;

/// Settings a resumed run keeps: they fix its data, its networks' shapes, or what it is; and
/// `snapshots`, whose ranking must span the whole run to mean "its K best iterations". A key
/// stands for itself and every key below it.
pub const FIXED_ON_RESUME: &[&str] = &[
    "preset",
    "task",
    "env",
    "method",
    "seed",
    "normalise_states",
    "random_pool",
    "m.hidden",
    "pi.hidden",
    "pi.average",
    "pi.members",
    "d.depth",
    "d.arch",
    "d.expert_window",
    "snapshots",
];

/// Changes the settings of the run in `dir` from its next iteration on: `key=value` overrides
/// (e.g. `iterations=40` to extend it) merged over its `config.toml`, which is rewritten. Each
/// change is appended to the run's `config-changes.log` with the iteration it takes effect at.
/// Returns the changes as (key, old value, new value).
///
/// Refused, with the run left as it was: a key of [`FIXED_ON_RESUME`], or fewer iterations than
/// the run has done.
pub fn amend_run(
    dir: &Path,
    overrides: &[String],
) -> Result<Vec<(String, String, String)>, TrainError> {
    let (cfg, _, _, _) = open_run(dir)?;
    // Not while another process trains the run: it would go on with the old settings.
    let _lock = crate::run::lock::RunLock::acquire(dir)?;
    let amended = cfg.with_overrides(overrides)?;
    let changes = cfg.changes_to(&amended);
    let path = dir.display().to_string();
    if let Some((key, from, to)) = changes.iter().find(|(k, _, _)| {
        FIXED_ON_RESUME
            .iter()
            .any(|f| k == f || k.starts_with(&format!("{f}.")))
    }) {
        return Err(TrainError::FixedOnResume {
            dir: path,
            key: key.clone(),
            stored: from.clone(),
            asked: to.clone(),
        });
    }
    let done =
        iterations_done(state::resolve(&dir.join(files::CHECKPOINTS).join("last")).as_deref())?;
    if amended.iterations < done {
        return Err(TrainError::IterationsDone {
            dir: path,
            asked: amended.iterations,
            done,
        });
    }
    if changes.is_empty() {
        return Ok(changes);
    }
    // The configuration first: it is what the run follows; the log only reports it.
    write_text(&dir.join(files::CONFIG), &amended.to_toml())?;
    let lines: Vec<String> = changes
        .iter()
        .map(|(key, from, to)| format!("{key} = {from} -> {to}"))
        .collect();
    log_changes(dir, done, &lines)?;
    Ok(changes)
}
