# Usage: .venv/bin/python scripts/python/refine_effort_probe.py EXPERT.npz ENV_ID [PAIRS] [W,W,...]
# (e.g. ../shared/data/experts/Ant-v5_trpo.npz Ant-v5 150 0,1e-3,1e-2,3e-2). Needs gymnasium 1.4
# + mujoco 3.17.
#
# What `refine.effort = w` (crates/cilo/src/algo/expert_starts.rs::refine_labels) does to the
# labels: the search of scripts/python/refine_search_probe.py (3 projected Gauss-Newton steps from
# the expert's action plus N(0, 0.15) noise, PAIRS expert transitions, default 150) with the
# effort term w|a|^2 added to the squared residual (in the expert states' std units). Per w it
# prints the labels' error to the expert's actions (overall and per dimension), the root mean
# square of the labels per dimension next to the expert's, the control cost 0.5|a|^2 per step,
# and the squared residual the search ends at (median, mean).
import sys

import gymnasium as gym
import numpy as np

path, env_id = sys.argv[1], sys.argv[2]
PAIRS = int(sys.argv[3]) if len(sys.argv) > 3 else 150
ws = [float(x) for x in sys.argv[4].split(",")] if len(sys.argv) > 4 else [0, 1e-3, 1e-2, 3e-2]
K = 3
kwargs = {"include_cfrc_ext_in_observation": False} if env_id.startswith("Ant") else {}
data = np.load(path)
S, A, N = data["states"], data["actions"], data["next_states"]
env = gym.make(env_id, **kwargs).unwrapped
env.reset(seed=0)
nq = env.model.nq
skip = nq + env.model.nv - S.shape[1]
sd = S.std(0) + 1e-8
lo, hi = env.action_space.low.astype(float), env.action_space.high.astype(float)

def next_state(i, a):
    env.set_state(np.concatenate([np.zeros(skip), S[i][: nq - skip]]), S[i][nq - skip :])
    env.do_simulation(a, env.frame_skip)
    return np.concatenate([env.data.qpos[skip:], env.data.qvel])

def residual(i, a):
    return (next_state(i, a) - N[i]) / sd

def search(i, act, w):
    r0 = residual(i, act)
    c0 = r0 @ r0 + w * act @ act
    for _ in range(K):
        h = 1e-3 * (hi - lo) / 2
        jac = np.zeros((len(r0), len(act)))
        for j in range(len(act)):
            hj = -h[j] if act[j] + h[j] > hi[j] else h[j]
            p = act.copy(); p[j] += hj
            jac[:, j] = (residual(i, p) - r0) / hj
        m = jac.T @ jac
        m += (1e-6 * np.trace(m) / len(act) + 1e-12) * np.eye(len(act)) + w * np.eye(len(act))
        delta = -np.linalg.solve(m, jac.T @ r0 + w * act)
        step, ok = 1.0, False
        for _ in range(3):
            cand = np.clip(act + step * delta, lo, hi)
            r = residual(i, cand)
            c = r @ r + w * cand @ cand
            if c < c0:
                act, r0, c0, ok = cand, r, c, True
                break
            step /= 2
        if not ok:
            break
    return act, r0 @ r0

rng = np.random.default_rng(0)
starts = [i for i in range(len(S) - 1) if not data["episode_starts"][i + 1]]
idx = rng.choice(starts, PAIRS, replace=False)
noise = rng.normal(0, 0.15, (PAIRS, A.shape[1]))
Ac = np.clip(A[idx], lo, hi)
print(f"expert: rms {np.sqrt((Ac**2).mean(0)).round(3)} ctrl/step {0.5*(Ac**2).sum(1).mean():.4f}")
for w in ws:
    labs, res = [], []
    for k, i in enumerate(idx):
        a, r2 = search(i, np.clip(Ac[k] + noise[k], lo, hi), w)
        labs.append(a); res.append(r2)
    L = np.array(labs)
    print(f"w={w:g}: label err {np.abs(L-Ac).mean():.4f} per dim {np.abs(L-Ac).mean(0).round(3)} rms {np.sqrt((L**2).mean(0)).round(3)} ctrl/step {0.5*(L**2).sum(1).mean():.4f} residual^2 median {np.median(res):.2e} mean {np.mean(res):.2e}", flush=True)
