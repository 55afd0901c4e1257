# Usage: .venv/bin/python scripts/python/refine_probe_cost.py EXPERTS_DIR [PAIRS]
# (e.g. ../shared/data/experts). Needs gymnasium 1.4 + mujoco 3.17.
#
# Would `refine` (crates/cilo/src/algo/expert_starts.rs::refine_labels) get cheaper without the
# mj_forward that setting a state runs? Each of its probes resets the simulator (mj_resetData),
# sets an expert state (qpos, qvel, then mj_forward, as Gymnasium's set_state), and steps
# frame_skip times with an action; mj_step runs mj_forward itself. For PAIRS expert states per
# task (default 500) it times the three parts from Python (so each includes a call's overhead)
# and checks that the same probe without the first mj_forward reaches the same state bit for bit.
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

experts = sys.argv[1]
PAIRS = int(sys.argv[2]) if len(sys.argv) > 2 else 500
TASKS = [
    ("Hopper-v5", "Hopper-v5_trpo.npz"),
    ("Swimmer-v5", "Swimmer-v5_trpo.npz"),
    ("HalfCheetah-v5", "HalfCheetah-v5_sac.npz"),
    ("Ant-v5", "Ant-v5_trpo.npz"),
]
for task, name in TASKS:
    kwargs = {"include_cfrc_ext_in_observation": False} if task.startswith("Ant") else {}
    env = gym.make(task, **kwargs).unwrapped
    m, d = env.model, env.data
    data = np.load(f"{experts}/{name}")
    S, A = data["states"].astype(np.float64), data["actions"].astype(np.float64)
    picked = np.random.default_rng(0).choice(len(S), min(PAIRS, len(S)), replace=False)
    skip = m.nq + m.nv - S.shape[1]  # leading qpos entries the observation leaves out

    def put(s):
        d.qpos[:skip] = 0.0
        d.qpos[skip:] = s[: m.nq - skip]
        d.qvel[:] = s[m.nq - skip :]

    def steps(a):
        d.ctrl[:] = a
        for _ in range(env.frame_skip):
            mujoco.mj_step(m, d)
        return np.concatenate([d.qpos, d.qvel])

    spent = {"reset": 0.0, "set + mj_forward": 0.0, "steps": 0.0}
    worst = 0.0
    for rep in range(3):  # the first pass warms up and is not timed
        for i in picked:
            t0 = time.perf_counter()
            mujoco.mj_resetData(m, d)
            t1 = time.perf_counter()
            put(S[i])
            mujoco.mj_forward(m, d)
            t2 = time.perf_counter()
            reached = steps(A[i])
            t3 = time.perf_counter()
            mujoco.mj_resetData(m, d)
            put(S[i])
            worst = max(worst, float(np.abs(steps(A[i]) - reached).max()))
            if rep:
                spent["reset"] += t1 - t0
                spent["set + mj_forward"] += t2 - t1
                spent["steps"] += t3 - t2
    total = sum(spent.values())
    shares = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in spent.items())
    print(
        f"{task}: {total / (2 * len(picked)) * 1e6:.1f} us a probe; {shares} "
        f"({env.frame_skip} mj_step); without the first mj_forward: max |difference| {worst:.1e}"
    )
