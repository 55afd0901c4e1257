# Usage: .venv/bin/python scripts/python/refine_search_probe.py EXPERT.npz ENV_ID [K] [PAIRS]
# (e.g. ../shared/data/experts/Ant-v5_trpo.npz Ant-v5 3). Needs gymnasium 1.4 + mujoco 3.17.
#
# How far can `refine.iterations` (crates/cilo/src/algo/expert_starts.rs::refine_labels) bring a
# label back to the expert's action on this task? For PAIRS expert transitions (default 150),
# from the expert's action plus N(0, 0.15) noise (about M's label error), it runs the same
# search in Python: K (default 3) projected Gauss-Newton steps, forward differences of 1e-3 of
# the box's half-width taken inwards at a bound, damping 1e-6 of the mean diagonal, a step kept
# only if it lowers the squared residual in the expert states' std units, halved twice at most.
# It prints
#   - how much each action dimension moves the next state there (finite differences of 0.05),
#   - the replay error of the expert's own action from the stored (f32) state,
#   - the labels' error after the search, and for the pairs it leaves more than 0.01 away, the
#     residual it stopped at against the residual of the expert's action: a lower residual at
#     the expert's action means the search stopped in a local minimum.
import sys

import gymnasium as gym
import numpy as np

path, env_id = sys.argv[1], sys.argv[2]
K = int(sys.argv[3]) if len(sys.argv) > 3 else 3
PAIRS = int(sys.argv[4]) if len(sys.argv) > 4 else 150
kwargs = {"include_cfrc_ext_in_observation": False} if env_id.startswith("Ant") else {}
data = np.load(path)
S, A, N = data["states"], data["actions"], data["next_states"]
env = gym.make(env_id, **kwargs).unwrapped
env.reset(seed=0)
nq = env.model.nq
skip = nq + env.model.nv - S.shape[1]  # leading qpos entries the observation leaves out
sd = S.std(0) + 1e-8
lo, hi = env.action_space.low.astype(float), env.action_space.high.astype(float)
probes = [0]


def next_state(i, a):
    probes[0] += 1
    env.set_state(np.concatenate([np.zeros(skip), S[i][: nq - skip]]), S[i][nq - skip :])
    env.do_simulation(a, env.frame_skip)
    return np.concatenate([env.data.qpos[skip:], env.data.qvel])


def residual(i, a):
    return (next_state(i, a) - N[i]) / sd


def search(i, act):
    r0 = residual(i, act)
    c0 = r0 @ r0
    for _ in range(K):
        h = 1e-3 * (hi - lo) / 2
        jac = np.zeros((len(r0), len(act)))
        for j in range(len(act)):
            hj = -h[j] if act[j] + h[j] > hi[j] else h[j]
            p = act.copy()
            p[j] += hj
            jac[:, j] = (residual(i, p) - r0) / hj
        m = jac.T @ jac
        m += (1e-6 * np.trace(m) / len(act) + 1e-12) * np.eye(len(act))
        delta = -np.linalg.solve(m, jac.T @ r0)
        step, accepted = 1.0, False
        for _ in range(3):
            cand = np.clip(act + step * delta, lo, hi)
            r = residual(i, cand)
            c = r @ r
            if c < c0:
                act, r0, c0, accepted = cand, r, c, True
                break
            step /= 2
        if not accepted:
            break
    return act, c0


rng = np.random.default_rng(1)
idx = rng.choice(len(S), PAIRS, replace=False)
sens, replay = [], []
for i in idx:
    base = next_state(i, A[i])
    replay.append(np.abs((base - N[i]) / sd).max())
    row = []
    for j in range(A.shape[1]):
        a = A[i].copy()
        h = 0.05 if a[j] < hi[j] - 0.05 else -0.05
        a[j] += h
        row.append(np.linalg.norm((next_state(i, a) - base) / sd) / abs(h))
    sens.append(row)
sens = np.array(sens)
print(f"{env_id}: {PAIRS} expert pairs, K = {K}")
print("  next-state change per unit action, median per dimension:", np.round(np.median(sens, 0), 2))
print("  share of pairs where a dimension moves it < 0.1:", np.round((sens < 0.1).mean(0), 2))
print("  replay of the expert's action, max over dims in std units: median %.1e, 99th pct %.1e"
      % (np.median(replay), np.percentile(replay, 99)))

starts = [np.clip(A[i] + rng.normal(0, 0.15, A.shape[1]), lo, hi) for i in idx]
probes[0] = 0
out = [search(i, s.copy()) for s, i in zip(starts, idx)]
start_err = np.array([np.abs(s - A[i]).mean() for s, i in zip(starts, idx)])
err = np.array([np.abs(a - A[i]).mean() for (a, _), i in zip(out, idx)])
print("  label error (mean |label - expert action|): start %.4f, after the search %.4f (median %.1e); "
      "%.2f of the pairs within 1e-3; %.1f simulator steps a pair"
      % (start_err.mean(), err.mean(), np.median(err), (err < 1e-3).mean(), probes[0] / PAIRS))
stuck = err > 1e-2
if stuck.any():
    c_found = np.array([c for _, c in out])[stuck]
    c_expert = np.array([np.sum(residual(i, A[i]) ** 2) for i in idx[stuck]])
    print("  %d pairs left > 0.01 away: squared residual where the search stopped, median %.1e; "
          "at the expert's action %.1e (lower there in %.2f of them: a local minimum)"
          % (stuck.sum(), np.median(c_found), np.median(c_expert), (c_expert < c_found).mean()))
