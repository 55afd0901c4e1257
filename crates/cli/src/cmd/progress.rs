//! Per-iteration reporting shared by the training commands: a progress bar, or JSON lines.

use cilo::run::metrics_log::IterationMetrics;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

/// Reports iterations as a progress bar (P, AER, |I_s|, fooled, ETA) or, quiet, as JSON lines.
pub struct IterationReport {
    bar: ProgressBar,
    json: bool,
}

impl IterationReport {
    /// A report over `total` iterations, `done` of them already run, labelled `prefix`.
    pub fn new(total: usize, done: usize, prefix: &str, json: bool) -> Self {
        let bar = if json {
            ProgressBar::hidden()
        } else {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{bar:30}] {pos}/{len} iterations, ETA {eta}  {msg}",
                )
                .expect("a valid template")
                .progress_chars("=> "),
            );
            bar.set_prefix(prefix.to_string());
            bar.set_position(done as u64);
            bar
        };
        IterationReport { bar, json }
    }

    /// Reports one finished iteration.
    pub fn iteration(&self, row: &IterationMetrics) {
        if self.json {
            println!("{}", json!(row));
        } else {
            self.bar.set_message(format!(
                "P {:.3} AER {:.1} |I_s| {} fooled {}",
                row.p_mean, row.aer_mean, row.is_size, row.fooled
            ));
            self.bar.inc(1);
        }
    }

    /// A line of status text above the bar (nothing under `--json`).
    pub fn status(&self, line: &str) {
        if !self.json {
            self.bar.println(line);
        }
    }

    /// Ends the bar.
    pub fn finish(&self) {
        self.bar.finish();
    }
}
