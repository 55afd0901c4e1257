//! The `cilo` command line: parses arguments and calls the libraries.

mod cmd;

use clap::{Parser, Subcommand};

/// Continuous Imitation Learning from Observation.
#[derive(Parser)]
#[command(name = "cilo", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Truncated path signature (or log-signature) of paths stored in a .npy file.
    Signature(cmd::signature::Args),
    /// Benchmarks that report timings (and ratios against the Python peers where a script gives them).
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Signature(args) => cmd::signature::run(args),
        Command::Bench(b) => cmd::bench::run(b),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
