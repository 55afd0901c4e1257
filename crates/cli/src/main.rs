//! The `cilo` command line: parses arguments and calls the libraries.

mod cmd;

use clap::{Parser, Subcommand};

/// Continuous Imitation Learning from Observation.
#[derive(Parser)]
// `cilo --version` names the build as each run's `machine.json` does: the version and the last
// commit that changed the code.
#[command(name = "cilo", version = cilo::run::machine::BUILD, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: a short CILO run on InvertedPendulum-v5 with a built-in expert.
    Demo(cmd::demo::Args),
    /// Collect episodes of a policy (random, an SB3 zoo agent, a linear controller) into a .npz.
    Collect(cmd::collect::Args),
    /// Train CILO (or a baseline) from expert states, or resume a run.
    Train(cmd::train::Args),
    /// Evaluate a run's policy: P and AER over fresh episodes.
    Eval(cmd::eval::Args),
    /// Reproduce the paper: every task x method x seed, the results table and the curves.
    Reproduce(cmd::reproduce::Args),
    /// Compare rows of several reproductions from their episodes.csv, with bootstrap intervals.
    Compare(cmd::compare::Args),
    /// List the environments with their observation and action sizes and bounds.
    Envs(cmd::envs::Args),
    /// Replay an action sequence from a given state and record what the environment returns.
    Replay(cmd::replay::Args),
    /// Truncated path signature (or log-signature) of paths stored in a .npy file.
    Signature(cmd::signature::Args),
    /// Benchmarks that report timings (and ratios against the Python peers where a script gives them).
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
}

fn main() -> std::process::ExitCode {
    exit_quietly_on_a_closed_pipe();
    let cli = Cli::parse();
    if runs_cilo_phases(&cli.command) {
        return_freed_buffers_to_the_os();
    }
    let result = match cli.command {
        Command::Demo(args) => cmd::demo::run(args),
        Command::Collect(args) => cmd::collect::run(args),
        Command::Train(args) => cmd::train::run(args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Reproduce(args) => cmd::reproduce::run(args),
        Command::Compare(args) => cmd::compare::run(args),
        Command::Envs(args) => cmd::envs::run(args),
        Command::Replay(args) => cmd::replay::run(args),
        Command::Signature(args) => cmd::signature::run(args),
        Command::Bench(b) => cmd::bench::run(b),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Restores the default SIGPIPE action (Rust ignores the signal), so `cilo ... | head` ends the
/// way other command-line tools do instead of panicking on the failed print. Files are always
/// written to a temporary name and renamed, so a run stopped this way leaves no partial file.
fn exit_quietly_on_a_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to the default is always sound.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// True for the commands that run or evaluate CILO's phases, whose memory is measured against
/// the 300 MB bar, and for the benchmarks of those phases and of their networks: they return
/// freed buffers to the system at once. The others (collecting, replay, signatures, and the
/// signature and environment benchmarks, which time the libraries on general workloads against
/// Python peers) keep glibc's defaults, the allocator a program that links the libraries gets
/// and the one the peers run with. Under this setting the signature workloads W1-W4 took
/// 10-30% longer (each call's scratch a fresh mapping).
fn runs_cilo_phases(command: &Command) -> bool {
    matches!(
        command,
        Command::Demo(_)
            | Command::Train(_)
            | Command::Eval(_)
            | Command::Reproduce(_)
            | Command::Bench(
                cmd::bench::BenchCommand::Iteration(_) | cmd::bench::BenchCommand::Nn(_)
            )
    )
}

/// Makes glibc serve every allocation of 128 KiB or more with its own mapping, so a buffer
/// freed between CILO's phases leaves the process at once. By default glibc raises that
/// threshold after the first large free and then keeps freed buffers in its heap: measured on
/// `cilo bench iteration --env HalfCheetah-v5`, the peak resident memory is 319 MB without
/// this and 297 MB with it.
fn return_freed_buffers_to_the_os() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes the allocator's tuning; it is called before any thread starts
    // (argument parsing starts none).
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text the previous message
/// already ends with (library errors often print their source themselves).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.ends_with(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}
