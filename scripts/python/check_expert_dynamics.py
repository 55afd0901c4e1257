# Usage: .venv/bin/python scripts/python/check_expert_dynamics.py EXPERT.npz ENV_ID NQ
# (e.g. ../shared/data/experts/Hopper-v5_trpo.npz Hopper-v5 6). Needs gymnasium 1.4 + mujoco 3.17.
# Is (s, a) -> s' in an expert file the Gymnasium v5 dynamics? One step from each state.
import sys, numpy as np, gymnasium as gym
name, envid, nq = sys.argv[1], sys.argv[2], int(sys.argv[3])
d = np.load(name)
S, A, N = d['states'], d['actions'], d['next_states']
env = gym.make(envid).unwrapped
env.reset(seed=0)
errs = []
for i in range(0, len(S), 97):
    s = S[i]
    qpos = np.concatenate([[0.0], s[:nq - 1]])
    qvel = s[nq - 1:]
    env.set_state(qpos, qvel)
    obs, *_ = env.step(A[i])
    errs.append(np.abs(obs - N[i]).max())
errs = np.array(errs)
print(name, 'one-step max|obs - next_state|: median', np.median(errs), 'p90', np.quantile(errs, .9), 'max', errs.max())
print('actions range', A.min(), A.max())
