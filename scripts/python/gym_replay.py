"""Replays initial states and action sequences in Gymnasium, for crates/envs/tests/parity.rs.

Usage: gym_replay.py DIR

DIR/meta.json: {"cases": [{"name": str, "env": "Hopper-v5", "kwargs": {...}, "steps": T}, ...]}
For case k the inputs are raw little-endian float64 files DIR/k.qpos0, DIR/k.qvel0 and
DIR/k.actions ((T, |a|) row-major). For each case this writes DIR/k.obs ((T+1, d) float64; row 0
is the observation of the initial state), DIR/k.rewards (T float64), DIR/k.terminated and
DIR/k.truncated (T uint8).

The env is made with gym.make(id, **kwargs) (so it has Gymnasium's TimeLimit), reset, then put
into the given state with set_state, exactly what the Rust `replay` does.
"""

import json
import os
import sys

import gymnasium as gym
import numpy as np


def run_case(directory, k, case):
    env = gym.make(case["env"], disable_env_checker=True, **case.get("kwargs", {}))
    raw = env.unwrapped
    qpos0 = np.fromfile(os.path.join(directory, f"{k}.qpos0"), dtype="<f8")
    qvel0 = np.fromfile(os.path.join(directory, f"{k}.qvel0"), dtype="<f8")
    actions = np.fromfile(os.path.join(directory, f"{k}.actions"), dtype="<f8")
    steps = case["steps"]
    actions = actions.reshape(steps, -1)
    env.reset(seed=0)
    raw.set_state(qpos0, qvel0)
    obs = [np.asarray(raw._get_obs(), dtype=np.float64)]
    rewards, terminated, truncated = [], [], []
    for t in range(steps):
        o, r, term, trunc, _ = env.step(actions[t].copy())
        obs.append(np.asarray(o, dtype=np.float64))
        rewards.append(float(r))
        terminated.append(bool(term))
        truncated.append(bool(trunc))
    env.close()
    np.asarray(obs, dtype="<f8").tofile(os.path.join(directory, f"{k}.obs"))
    np.asarray(rewards, dtype="<f8").tofile(os.path.join(directory, f"{k}.rewards"))
    np.asarray(terminated, dtype=np.uint8).tofile(os.path.join(directory, f"{k}.terminated"))
    np.asarray(truncated, dtype=np.uint8).tofile(os.path.join(directory, f"{k}.truncated"))


def main():
    directory = sys.argv[1]
    with open(os.path.join(directory, "meta.json")) as f:
        meta = json.load(f)
    for k, case in enumerate(meta["cases"]):
        run_case(directory, k, case)


if __name__ == "__main__":
    main()
