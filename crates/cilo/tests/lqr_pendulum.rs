//! The demo's expert: an LQR controller made from the environment balances InvertedPendulum-v5.

use cilo::lqr::lqr_controller;

#[test]
fn lqr_balances_the_inverted_pendulum_for_the_whole_episode() {
    let mut env = envs::make("InvertedPendulum-v5").unwrap();
    let ctrl = lqr_controller(env.as_mut(), &[0.0, 0.0], &[1.0, 10.0, 0.1, 0.1], &[0.1]).unwrap();
    for seed in 0..5 {
        let mut obs = env.reset(Some(seed));
        let mut ret = 0.0;
        for _ in 0..1000 {
            let step = env.step(&ctrl.act(&obs)).unwrap();
            ret += step.reward;
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        assert_eq!(ret, 1000.0, "seed {seed}: gain {:?}", ctrl.gain);
    }
}
