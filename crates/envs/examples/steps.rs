//! Steps per second of every task: `cargo run --release -p envs --example steps [STEPS]`
//! (the same measurement as `cilo bench envs`, without the rest of the workspace).

fn main() -> Result<(), envs::EnvError> {
    let steps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    println!(
        "{:<22} {:>14} {:>18}",
        "env", "single steps/s", "vec 16x2 steps/s"
    );
    for id in envs::ids() {
        let one = envs::bench::single_env_rate(id, steps)?;
        let vec = envs::bench::vec_env_rate(id, 16, 2, steps)?;
        println!("{id:<22} {one:>14.0} {vec:>18.0}");
    }
    Ok(())
}
