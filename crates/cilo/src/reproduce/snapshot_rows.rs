//! Each run's snapshots as one policy (`snapshots = K`): the rows' seeds evaluated again with
//! the pis of their K iterations of highest rollout P acting together, on the same episodes as
//! their best checkpoints. A run's snapshots cost no more training than the run, so unlike the
//! seeds' ensemble these figures compare with the table's rows, and CILO's with the other
//! methods' under the same rule.

use std::path::Path;

use serde::Serialize;

use super::intervals::{difference_interval, interval, Interval, Verdict};
use super::ResultRow;
use crate::algo::eval::kept_snapshots;
use crate::algo::eval::{EpisodeSpread, FAILED_BELOW};
use crate::algo::{evaluate_snapshots, Episodes, TrainError};

/// How a row's seeds do with their snapshots as one policy each.
#[derive(Debug, Clone, Serialize)]
pub struct SnapshotFigures {
    /// Snapshots per seed.
    pub k: usize,
    /// Each seed's P.
    pub p_seeds: Vec<f64>,
    /// Mean P over seeds.
    pub p_mean: f64,
    /// Standard deviation of the seeds' P.
    pub p_std: f64,
    /// The 95% bootstrap interval of `p_mean`, as the row's.
    pub p_lo95: f64,
    /// Its upper end.
    pub p_hi95: f64,
    /// All seeds' episodes together: the median episode and those that went wrong.
    pub spread: EpisodeSpread,
    /// Each seed's episode scores, in order.
    #[serde(skip)]
    pub episode_p: Vec<Vec<f64>>,
}

/// The snapshots a row can evaluate: the fewest any of its runs has kept (`kept[i]`: run i's);
/// `None` when one of them kept none.
pub fn common_k(kept: &[usize]) -> Option<usize> {
    let k = kept.iter().copied().min()?;
    (k > 0).then_some(k)
}

/// Evaluates each run in `dirs` with its snapshots as one policy on its episodes (those of its
/// best checkpoint's evaluation), as many for every run as the one that kept the fewest;
/// `None` when one of them kept none.
pub fn evaluate_row(
    dirs: &[(&Path, Episodes)],
    threads: usize,
) -> Result<Option<SnapshotFigures>, TrainError> {
    let mut kept = Vec::with_capacity(dirs.len());
    for (dir, _) in dirs {
        kept.push(kept_snapshots(dir)?.0.len());
    }
    let Some(k) = common_k(&kept) else {
        return Ok(None);
    };
    let mut episode_p = Vec::with_capacity(dirs.len());
    let mut p_seeds = Vec::with_capacity(dirs.len());
    for &(dir, episodes) in dirs {
        let e = evaluate_snapshots(dir, k, episodes, threads)?;
        episode_p.push(e.references.p_of(&e.returns));
        p_seeds.push(e.p_mean);
    }
    let (p_mean, p_std) = crate::algo::steps::mean_std(&p_seeds);
    let ci = interval(&episode_p).unwrap_or(Interval {
        lo: f64::NAN,
        hi: f64::NAN,
    });
    Ok(Some(SnapshotFigures {
        k,
        p_seeds,
        p_mean,
        p_std,
        p_lo95: ci.lo,
        p_hi95: ci.hi,
        spread: EpisodeSpread::of(&episode_p.concat()),
        episode_p,
    }))
}

/// The cells `results.csv` ends its row with: `snapshots,p_snapshots,p_snapshots_std,
/// p_snapshots_lo95,p_snapshots_hi95` (empty without snapshots).
pub fn csv_cells(r: &ResultRow) -> String {
    r.snapshots.as_ref().map_or_else(
        || ",,,,".to_string(),
        |s| {
            format!(
                "{},{:.4},{:.4},{:.4},{:.4}",
                s.k, s.p_mean, s.p_std, s.p_lo95, s.p_hi95
            )
        },
    )
}

/// The part of `results.md` on the rows' snapshots; empty when no row has them.
pub fn section(rows: &[ResultRow]) -> String {
    let with: Vec<(&ResultRow, &SnapshotFigures)> = rows
        .iter()
        .filter_map(|r| r.snapshots.as_ref().map(|s| (r, s)))
        .collect();
    if with.is_empty() {
        return String::new();
    }
    let mut md = format!(
        "\n**Each run's snapshots as one policy.** Each seed's K iterations of highest rollout P (`snapshots = K`), acting together with the mean of their actions (each clipped to the action box), on the seed's own evaluation episodes, the same as its best checkpoint's in the table. A run's snapshots cost no more training than the run, so these compare with the table's rows; the interval is the same bootstrap.\n\n| task | method | seeds | K | P, best checkpoint (the table) | P, snapshots (mean +- std) | P of each seed | 95% interval | median episode P | episodes under P {FAILED_BELOW} |\n|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for &(r, s) in &with {
        let seeds = s
            .p_seeds
            .iter()
            .map(|p| format!("{p:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        md.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} +- {:.3} | {:.3} +- {:.3} | {seeds} | [{:.3}, {:.3}] | {:.3} | {} of {} |\n",
            r.task,
            r.method,
            r.seeds,
            s.k,
            r.p_mean,
            r.p_std,
            s.p_mean,
            s.p_std,
            s.p_lo95,
            s.p_hi95,
            s.spread.p_median,
            s.spread.failed,
            s.spread.episodes
        ));
    }
    let mut against = String::new();
    for &(r, s) in with.iter().filter(|(r, _)| r.method != "cilo") {
        let Some((_, c)) = with
            .iter()
            .find(|(c, _)| c.task == r.task && c.method == "cilo")
        else {
            continue;
        };
        let Some(i) = difference_interval(&c.episode_p, &s.episode_p) else {
            continue;
        };
        against.push_str(&format!(
            "| {} | {} | {:+.3} | [{:+.3}, {:+.3}] | {} |\n",
            r.task,
            r.method,
            c.p_mean - s.p_mean,
            i.lo,
            i.hi,
            Verdict::of(i).word()
        ));
    }
    if !against.is_empty() {
        md.push_str(
            "\nCILO against the other methods, every run with its snapshots:\n\n| task | method | CILO - method | 95% interval | CILO is |\n|---|---|---|---|---|\n",
        );
        md.push_str(&against);
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_evaluates_the_fewest_snapshots_its_runs_kept() {
        assert_eq!(common_k(&[5, 3]), Some(3));
        assert_eq!(common_k(&[5, 0]), None);
        assert_eq!(common_k(&[]), None);
    }
}
