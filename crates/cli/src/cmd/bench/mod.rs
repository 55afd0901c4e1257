//! `cilo bench ...`: timing commands.

pub mod envs;
pub mod iteration;
pub mod nn;
pub mod sig;

use clap::Subcommand;

/// Which benchmark to run.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Path-signature workloads W1-W5.
    Sig(sig::Args),
    /// Environment steps per second, single and vectorised.
    Envs(envs::Args),
    /// Training and inference of the networks M, pi and D.
    Nn(nn::Args),
    /// One full CILO iteration of a preset, by phase.
    Iteration(iteration::Args),
}

/// Runs one benchmark.
pub fn run(cmd: BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Sig(a) => sig::run(a),
        BenchCommand::Envs(a) => envs::run(a),
        BenchCommand::Nn(a) => nn::run(a),
        BenchCommand::Iteration(a) => iteration::run(a),
    }
}
