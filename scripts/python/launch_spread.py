# Usage: .venv/bin/python scripts/python/launch_spread.py EXPERT.npz [STEP,STEP,...]
# (e.g. ../shared/data/experts/HalfCheetah-v5_sac.npz). Needs numpy only.
#
# How sparse an expert's launch is (`recovery.launch_steps`, `recovery.launch_share`): the
# expert's episodes all start from rest and reach their gait within some tens of steps, and in
# those steps each episode's states lie farther from the other episodes' than anywhere later.
# It prints the expert's reward per step over windows of the episode, and, at each STEP (default
# 0,5,10,20,30,50,80,120,200,500), the distance from each episode's state at that step to the
# nearest state of the other episodes (at any step), as a root mean square per dimension in units
# of the expert's own state standard deviations (the runs' normaliser also counts the random
# pool's states, so its units are somewhat wider): median and largest over the episodes.
# Episodes are cut at `episode_starts`.
import sys

import numpy as np

path = sys.argv[1]
steps = [int(s) for s in sys.argv[2].split(",")] if len(sys.argv) > 2 else [0, 5, 10, 20, 30, 50, 80, 120, 200, 500]
z = np.load(path)
states, rewards = z["states"].astype(np.float64), z["rewards"].astype(np.float64)
starts = np.flatnonzero(z["episode_starts"])
bounds = list(zip(starts, list(starts[1:]) + [len(states)]))
mu, sd = states.mean(0), states.std(0)
sd[sd == 0] = 1.0
norm = (states - mu) / sd
episodes = [norm[a:b] for a, b in bounds]
print(f"{path}: {len(episodes)} episodes of {min(b - a for a, b in bounds)}-{max(b - a for a, b in bounds)} steps")
edges = [0, 10, 25, 50, 100, 200, min(b - a for a, b in bounds)]
for lo, hi in zip(edges, edges[1:]):
    per_step = np.mean([rewards[a + lo : a + hi].mean() for a, _ in bounds])
    print(f"steps {lo:4d}-{hi - 1:4d}: reward per step {per_step:.2f}")
for t in steps:
    ds = []
    for i, ep in enumerate(episodes):
        if t >= len(ep):
            continue
        others = np.concatenate([e for j, e in enumerate(episodes) if j != i])
        ds.append(np.sqrt(((others - ep[t]) ** 2).mean(1)).min())
    if ds:
        print(f"step {t:4d}: distance to the other episodes' nearest state: median {np.median(ds):.3f}, largest {np.max(ds):.3f}")
