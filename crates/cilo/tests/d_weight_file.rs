//! Where a run keeps D's first layer: in a temporary file when it is HalfCheetah's 45M weights,
//! in memory when it is small (the numbers of `crates/cilo/src/nn/README.md`, "D and memory").

use cilo::algo::trainer::build_nets;
use cilo::config::Config;

fn first_layer_in_file(task: &str, obs: usize, act: usize) -> (usize, bool) {
    let cfg = Config::resolve("refine", task, None, &[]).unwrap();
    let sig_len = pathsig::sig_length(obs, cfg.d.depth).unwrap();
    let nets = build_nets(&cfg, obs, act, sig_len).unwrap();
    let d = nets.d.expect("CILO has a D");
    let w = &d.network().params()[0];
    assert_eq!(w.name, "input.weight");
    (w.len(), w.is_in_file())
}

#[test]
fn halfcheetah_s_d_keeps_its_first_layer_in_a_file_and_hopper_s_in_memory() {
    // 88,740 x 512: 182 MB that the process no longer holds.
    assert_eq!(
        first_layer_in_file("HalfCheetah-v5", 17, 6),
        (88_740 * 512, true)
    );
    // 16,104 x 512 = 8.2M weights: under the 2^24 threshold.
    assert_eq!(
        first_layer_in_file("Hopper-v5", 11, 3),
        (16_104 * 512, false)
    );
}
