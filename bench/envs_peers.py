"""Env steps per second: Gymnasium 1.4 (Python, MuJoCo 3.17.0) against cilo's Rust envs.

Usage (from the repository root, after scripts/setup and cargo build --release):
    .venv/bin/python bench/envs_peers.py [--steps N] [--cilo PATH] [--threads T] [--json]

For every task this times Gymnasium's `env.step` loop (gym.make with its default wrappers,
random actions drawn beforehand, reset when an episode ends), then runs
`cilo bench envs --json --envs ID` in the same run, task by task, so that both sides see the same
machine load, and prints the ratios:
    single = cilo one env, one thread / Gymnasium       (bars: >= 2.5 on Hopper-v5, >= 2 on all)
    vec    = cilo vectorised env on T threads / cilo single   (bar: >= 1.8 with T = 2)

Two ceilings come from the same `cilo bench envs` run:
    mujoco only = env steps / seconds spent inside libmujoco's calls (mj_step, mj_rnePostConstraint,
                  reset) in cilo's single-env loop. No binding of the same libmujoco steps one env
                  faster, so bound = mujoco only / Gymnasium is the largest `single` ratio there is.
    independent = T single envs on T threads with no coordination; indep = that / cilo single is
                  what the cores give, the ceiling of `vec`.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

TASKS = ["Hopper-v5", "HalfCheetah-v5", "Ant-v5", "Swimmer-v5", "InvertedPendulum-v5", "Walker2d-v5"]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def gym_rate(env_id, steps):
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(1000, low.shape[0])).astype(env.action_space.dtype)
    env.reset(seed=0)

    def run(n):
        for t in range(n):
            _, _, term, trunc, _ = env.step(actions[t % 1000])
            if term or trunc:
                env.reset()

    run(steps // 10)
    t0 = time.perf_counter()
    run(steps)
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def cilo_rates(cilo, env_id, steps, threads):
    out = subprocess.run(
        [cilo, "bench", "envs", "--json", "--steps", str(steps), "--threads", str(threads), "--envs", env_id],
        check=True, capture_output=True, text=True,
    ).stdout
    line = [json.loads(l) for l in out.splitlines() if l.startswith("{")][0]
    return (line["single_steps_per_s"], line["vec_steps_per_s"], line["mujoco_only_steps_per_s"],
            line["independent_steps_per_s"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cilo", default=os.environ.get("CILO_BIN", os.path.join(ROOT, "target", "release", "cilo")))
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = ap.parse_args()
    if not os.path.exists(args.cilo):
        sys.exit(f"{args.cilo} not found: run cargo build --release (or pass --cilo / CILO_BIN)")
    print(f"# load average before: {os.getloadavg()}", file=sys.stderr)
    if not args.json:
        print(f"{'env':<22} {'gymnasium':>10} {'cilo 1thr':>10} {'ratio':>6} {'mujoco only':>11} "
              f"{'bound':>6} {'cilo vec':>10} {'vec/1thr':>8} {'indep':>6}  bars")
    ok_all = True
    for env_id in args.tasks.split(","):
        g = gym_rate(env_id, args.steps)
        one, vec, mj, free = cilo_rates(args.cilo, env_id, args.steps, args.threads)
        ratio, scale, bound, indep = one / g, vec / one, mj / g, free / one
        bar = 2.5 if env_id == "Hopper-v5" else 2.0
        ok = ratio >= bar and (args.threads != 2 or scale >= 1.8)
        ok_all &= ok
        if args.json:
            print(json.dumps({"env": env_id, "gymnasium_steps_per_s": g, "cilo_single_steps_per_s": one,
                              "cilo_vec_steps_per_s": vec, "vec_threads": args.threads,
                              "single_ratio": ratio, "vec_over_single": scale,
                              "mujoco_only_steps_per_s": mj, "single_ratio_bound": bound,
                              "independent_steps_per_s": free, "independent_over_single": indep,
                              "bars_met": ok}))
        else:
            print(f"{env_id:<22} {g:>10.0f} {one:>10.0f} {ratio:>5.2f}x {mj:>11.0f} {bound:>5.2f}x "
                  f"{vec:>10.0f} {scale:>7.2f}x {indep:>5.2f}x  "
                  f"{'ok' if ok else 'MISSED'} (single >= {bar}x)")
    print(f"# load average after: {os.getloadavg()}", file=sys.stderr)
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
