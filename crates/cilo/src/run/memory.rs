//! The memory a run takes: the process's peak resident set (Linux's `VmHWM`), and how many runs
//! the process trains at once, so that a run's peak is not read as its own when it shares one.
//!
//! Each [`Trainer`](crate::algo::Trainer) holds an [`InProcess`] while it exists. The first of
//! them in a process that trains no other run resets the kernel's peak counter, so a run trained
//! alone (`cilo train`, or `cilo reproduce --jobs 1`) records its own peak, not that of a run
//! before it in the same process.

use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs this process is training now.
static LIVE: AtomicUsize = AtomicUsize::new(0);

/// A run being trained in this process; dropping it ends its count.
#[derive(Debug)]
pub struct InProcess(());

impl InProcess {
    /// Counts a run in, resetting the peak counter when it is the only one.
    pub fn enter() -> InProcess {
        if LIVE.fetch_add(1, Ordering::SeqCst) == 0 {
            reset_peak_rss();
        }
        InProcess(())
    }
}

impl Drop for InProcess {
    fn drop(&mut self) {
        LIVE.fetch_sub(1, Ordering::SeqCst);
    }
}

/// How many runs this process is training now (0 outside training).
pub fn runs_in_process() -> usize {
    LIVE.load(Ordering::SeqCst)
}

/// Resets the kernel's peak-RSS counter of this process (Linux; ignored elsewhere).
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The peak resident memory of this process since the last reset, in MB (`None` where the
/// system does not say: no `/proc`).
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse::<f64>()
        .ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_counts_while_it_exists_and_the_peak_covers_what_it_touched() {
        let before = runs_in_process();
        let run = InProcess::enter();
        assert!(runs_in_process() > before);
        if let Some(start) = peak_rss_mb() {
            // 64 MB written page by page must show in the peak (other tests may add to it).
            let block = vec![1u8; 64 << 20];
            let peak = peak_rss_mb().unwrap();
            assert!(peak >= start.max(64.0), "{start} -> {peak}");
            assert_eq!(block.iter().map(|&b| b as usize).sum::<usize>(), 64 << 20);
        }
        drop(run);
    }
}
