//! `metrics.csv`: one row of figures per iteration, appended as the run goes.

use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The figures of one iteration (the columns of `metrics.csv`, in order).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationMetrics {
    /// Iteration index, from 0.
    pub iteration: usize,
    /// M's mean training loss over its pass.
    pub m_train_loss: f64,
    /// M's mean absolute validation error.
    pub m_val_error: f64,
    /// Mean absolute error of the labels pi learns (M's, refined through the simulator under
    /// `refine`) against the expert's own actions: how good they are. A diagnostic only (CILO
    /// never trains on expert actions); NaN for BC, which has no M.
    pub m_expert_error: f64,
    /// Mean over action dimensions of sigma (the exploration scale).
    pub sigma: f64,
    /// pi's mean training loss over its pass.
    pub pi_loss: f64,
    /// Average episodic return of the rollouts.
    pub aer_mean: f64,
    /// Standard deviation of the rollouts' returns.
    pub aer_std: f64,
    /// Mean performance P of the rollouts.
    pub p_mean: f64,
    /// Standard deviation of P.
    pub p_std: f64,
    /// D's training accuracy over its pass.
    pub d_accuracy: f64,
    /// Agent episodes D classified as expert.
    pub fooled: usize,
    /// Agent episodes admitted into `I_s` this iteration.
    pub admitted: usize,
    /// Transitions in `I_s` after this iteration.
    pub is_size: usize,
    /// Environment steps taken by the run so far: the random pool, the bursts from the expert's
    /// states, the replays of M's labels, the recovery walks, the label searches and
    /// `self_imitation`'s noisy episodes included.
    pub env_steps: u64,
    /// Seconds spent training M.
    pub secs_m: f64,
    /// Seconds spent labelling the expert and training pi.
    pub secs_pi: f64,
    /// Seconds spent rolling out (`self_imitation`'s noisy episodes and D's scores of them
    /// included).
    pub secs_rollout: f64,
    /// Seconds spent on signatures and D.
    pub secs_d: f64,
    /// Seconds of the whole iteration.
    pub secs_total: f64,
    /// The process's peak resident memory at the end of this iteration, MB, since the first of
    /// the runs it was training then started (see [`crate::run::memory`]); NaN where not
    /// recorded (no `/proc`, or a row logged before cilo recorded it).
    pub peak_mb: f64,
    /// Runs the process was training during this iteration, this one included (more than 1:
    /// `peak_mb` is theirs together); 0 where not recorded.
    pub runs_in_process: usize,
    /// How close the labels pi learns (as for `m_expert_error`) lead from the expert's states
    /// to its next states, one simulator step each: the mean absolute difference in units of
    /// the state normaliser's standard deviations (raw units without `normalise_states`).
    /// Unlike `m_expert_error` it reads no expert action, so learning from observation can
    /// measure it. A diagnostic (its steps are not in `env_steps`); NaN for BC, for tasks whose
    /// observation cannot be set as a state, and for rows logged before cilo recorded it.
    pub label_replay_error: f64,
    /// Mean P of the noisy episodes D judged for pi (`self_imitation`); NaN where it did not
    /// run (off, no D, iteration 0) or for rows logged before cilo recorded it.
    pub self_p_all: f64,
    /// Mean P of those of them pi learned from, the ones D scored highest; NaN as above, and
    /// where none was kept.
    pub self_p_kept: f64,
    /// How many of them pi learned from; 0 where it did not run or was not recorded.
    pub self_kept: usize,
}

const COLUMNS: &[&str] = &[
    "iteration",
    "m_train_loss",
    "m_val_error",
    "m_expert_error",
    "sigma",
    "pi_loss",
    "aer_mean",
    "aer_std",
    "p_mean",
    "p_std",
    "d_accuracy",
    "fooled",
    "admitted",
    "is_size",
    "env_steps",
    "secs_m",
    "secs_pi",
    "secs_rollout",
    "secs_d",
    "secs_total",
    "peak_mb",
    "runs_in_process",
    "label_replay_error",
    "self_p_all",
    "self_p_kept",
    "self_kept",
];

/// The headers of older logs, as the number of leading [`COLUMNS`] they hold: before the
/// memory columns (20), before `label_replay_error` (22), before the `self_imitation`
/// columns (23), and before `self_kept` (25). They are read (the missing figures as not
/// recorded), and given the full header when a resumed run rewrites them.
const OLDER_HEADERS: [usize; 4] = [20, 22, 23, 25];

impl IterationMetrics {
    fn to_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.1},{},{},{},{},{}",
            self.iteration,
            self.m_train_loss,
            self.m_val_error,
            self.m_expert_error,
            self.sigma,
            self.pi_loss,
            self.aer_mean,
            self.aer_std,
            self.p_mean,
            self.p_std,
            self.d_accuracy,
            self.fooled,
            self.admitted,
            self.is_size,
            self.env_steps,
            self.secs_m,
            self.secs_pi,
            self.secs_rollout,
            self.secs_d,
            self.secs_total,
            self.peak_mb,
            self.runs_in_process,
            self.label_replay_error,
            self.self_p_all,
            self.self_p_kept,
            self.self_kept
        )
    }

    /// One row of a log whose header holds the first `columns` of [`COLUMNS`]; `None` for a
    /// row of another length (one cut short by a kill) or with a field that does not parse.
    fn from_row(line: &str, columns: usize) -> Option<IterationMetrics> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != columns {
            return None;
        }
        let x = |i: usize| f[i].parse::<f64>().ok();
        let n = |i: usize| f[i].parse::<usize>().ok();
        // A figure the log's header has, or the "not recorded" value where it has not.
        let x_or_nan = |i: usize| if i < columns { x(i) } else { Some(f64::NAN) };
        let n_or_0 = |i: usize| if i < columns { n(i) } else { Some(0) };
        Some(IterationMetrics {
            iteration: n(0)?,
            m_train_loss: x(1)?,
            m_val_error: x(2)?,
            m_expert_error: x(3)?,
            sigma: x(4)?,
            pi_loss: x(5)?,
            aer_mean: x(6)?,
            aer_std: x(7)?,
            p_mean: x(8)?,
            p_std: x(9)?,
            d_accuracy: x(10)?,
            fooled: n(11)?,
            admitted: n(12)?,
            is_size: n(13)?,
            env_steps: f[14].parse().ok()?,
            secs_m: x(15)?,
            secs_pi: x(16)?,
            secs_rollout: x(17)?,
            secs_d: x(18)?,
            secs_total: x(19)?,
            peak_mb: x_or_nan(20)?,
            runs_in_process: n_or_0(21)?,
            label_replay_error: x_or_nan(22)?,
            self_p_all: x_or_nan(23)?,
            self_p_kept: x_or_nan(24)?,
            self_kept: n_or_0(25)?,
        })
    }
}

/// The append-only `metrics.csv` of a run.
pub struct MetricsLog {
    path: PathBuf,
    file: File,
    rows: Vec<IterationMetrics>,
}

impl MetricsLog {
    /// Creates a new log with its header.
    pub fn create(path: &Path) -> io::Result<MetricsLog> {
        let mut file = File::create(path)?;
        writeln!(file, "{}", COLUMNS.join(","))?;
        file.flush()?;
        Ok(MetricsLog {
            path: path.to_path_buf(),
            file,
            rows: Vec::new(),
        })
    }

    /// Reads the rows of an existing log without touching the file (a run may be appending to
    /// it), skipping a row cut short by a kill.
    pub fn read(path: &Path) -> io::Result<Vec<IterationMetrics>> {
        let reader = BufReader::new(File::open(path)?);
        let mut rows = Vec::new();
        let mut columns = COLUMNS.len();
        for (i, line) in reader.lines().enumerate() {
            let line = line?;
            if i == 0 {
                columns = OLDER_HEADERS
                    .into_iter()
                    .chain([COLUMNS.len()])
                    .find(|&n| line == COLUMNS[..n].join(","))
                    .ok_or_else(|| {
                        io::Error::new(
                            io::ErrorKind::InvalidData,
                            format!(
                                "{}: unexpected header '{line}' (expected '{}')",
                                path.display(),
                                COLUMNS.join(",")
                            ),
                        )
                    })?;
                continue;
            }
            rows.extend(IterationMetrics::from_row(&line, columns));
        }
        Ok(rows)
    }

    /// Opens an existing log for a resumed run, keeping only the rows of iterations below
    /// `iterations_done` (rows written after the last checkpoint are dropped, since the resumed run
    /// computes those iterations again). The file is rewritten atomically, so only the run's
    /// own trainer may call it; [`MetricsLog::read`] is for everyone else.
    pub fn resume(path: &Path, iterations_done: usize) -> io::Result<MetricsLog> {
        let mut rows = Self::read(path)?;
        // A row cut short by a kill is dropped (by `read`) like a row past the checkpoint.
        rows.retain(|row| row.iteration < iterations_done);
        let mut text = COLUMNS.join(",");
        text.push('\n');
        for row in &rows {
            text.push_str(&row.to_row());
            text.push('\n');
        }
        crate::run::atomic::write_atomic(path, text.as_bytes())?;
        let file = OpenOptions::new().append(true).open(path)?;
        Ok(MetricsLog {
            path: path.to_path_buf(),
            file,
            rows,
        })
    }

    /// Appends one row and flushes it.
    pub fn push(&mut self, row: IterationMetrics) -> io::Result<()> {
        writeln!(self.file, "{}", row.to_row())?;
        self.file.flush()?;
        self.rows.push(row);
        Ok(())
    }

    /// Every row so far.
    pub fn rows(&self) -> &[IterationMetrics] {
        &self.rows
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_leaves_a_log_that_is_being_appended_to_alone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        let mut log = MetricsLog::create(&path).unwrap();
        let row = |iteration| IterationMetrics {
            iteration,
            ..IterationMetrics::default()
        };
        log.push(row(0)).unwrap();
        assert_eq!(MetricsLog::read(&path).unwrap().len(), 1);
        // The trainer's next row still reaches the file that readers see.
        log.push(row(1)).unwrap();
        let rows = MetricsLog::read(&path).unwrap();
        assert_eq!(rows.iter().map(|r| r.iteration).collect::<Vec<_>>(), [0, 1]);
    }

    #[test]
    fn resume_drops_rows_past_the_checkpoint_and_torn_rows() {
        let dir = std::env::temp_dir().join(format!("cilo-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.csv");
        let mut log = MetricsLog::create(&path).unwrap();
        for i in 0..4 {
            log.push(IterationMetrics {
                iteration: i,
                p_mean: i as f64 / 4.0,
                ..Default::default()
            })
            .unwrap();
        }
        drop(log);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        write!(f, "4,0.1,0.2").unwrap();
        drop(f);
        let log = MetricsLog::resume(&path, 3).unwrap();
        assert_eq!(log.rows().len(), 3);
        assert_eq!(log.rows()[2].p_mean, 0.5);
        let again = MetricsLog::resume(&path, 10).unwrap();
        assert_eq!(again.rows(), log.rows());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn logs_from_before_the_newer_columns_are_read_and_resumed_into_the_full_header() {
        for columns in OLDER_HEADERS {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("metrics.csv");
            let row = IterationMetrics {
                iteration: 0,
                p_mean: 0.5,
                secs_total: 2.0,
                peak_mb: 99.0,
                runs_in_process: 1,
                label_replay_error: 0.75,
                self_p_all: 0.25,
                self_p_kept: 0.5,
                self_kept: 4,
                ..Default::default()
            }
            .to_row();
            let old_row: Vec<&str> = row.split(',').take(columns).collect();
            let old = format!("{}\n{}\n", COLUMNS[..columns].join(","), old_row.join(","));
            std::fs::write(&path, old).unwrap();
            let rows = MetricsLog::read(&path).unwrap();
            assert_eq!(rows.len(), 1, "{columns} columns");
            assert_eq!((rows[0].p_mean, rows[0].secs_total), (0.5, 2.0));
            if columns < 25 {
                assert!(rows[0].self_p_all.is_nan() && rows[0].self_p_kept.is_nan());
            } else {
                assert_eq!((rows[0].self_p_all, rows[0].self_p_kept), (0.25, 0.5));
            }
            assert_eq!(rows[0].self_kept, 0, "not recorded before its column");
            if columns < 23 {
                assert!(rows[0].label_replay_error.is_nan());
            } else {
                assert_eq!(rows[0].label_replay_error, 0.75);
            }
            if columns < 22 {
                assert!(rows[0].peak_mb.is_nan());
                assert_eq!(rows[0].runs_in_process, 0);
            } else {
                assert_eq!((rows[0].peak_mb, rows[0].runs_in_process), (99.0, 1));
            }
            let mut log = MetricsLog::resume(&path, 1).unwrap();
            log.push(IterationMetrics {
                iteration: 1,
                peak_mb: 123.4,
                runs_in_process: 2,
                label_replay_error: 0.25,
                self_p_all: 0.5,
                self_p_kept: 0.625,
                self_kept: 3,
                ..Default::default()
            })
            .unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            assert_eq!(text.lines().next().unwrap(), COLUMNS.join(","));
            let rows = MetricsLog::read(&path).unwrap();
            assert_eq!(rows.len(), 2, "{columns} columns, resumed");
            assert_eq!(rows[0].self_p_all.is_nan(), columns < 25);
            assert_eq!(
                (
                    rows[1].peak_mb,
                    rows[1].runs_in_process,
                    rows[1].label_replay_error,
                    rows[1].self_p_all,
                    rows[1].self_p_kept,
                    rows[1].self_kept
                ),
                (123.4, 2, 0.25, 0.5, 0.625, 3)
            );
        }
    }

    #[test]
    fn a_log_with_another_header_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        std::fs::write(&path, "iteration,p\n0,1\n").unwrap();
        let e = MetricsLog::read(&path).unwrap_err().to_string();
        assert!(
            e.contains("metrics.csv") && e.contains("unexpected header"),
            "{e}"
        );
    }
}
