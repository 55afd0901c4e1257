#!/usr/bin/env python3
"""One CILO iteration the way the authors' PyTorch code runs it, timed by phase, next to
`cilo bench iteration` on the same data in the same run.

The Python side follows the structure of the original loop (train_cilo.py): M for one pass over
I_pre.train (then a validation pass for sigma), the expert labelled by M, pi for one pass over the
expert pairs repeated 10 times (loss x100, gradients clamped to [-1, 1]), 50 episodes rolled out
one at a time in a single Gymnasium env with one pi forward per step, the agent episodes'
signatures (pysiglib), and one pass of D at batch 4 over 50 agent + 50 expert signatures. The
networks are the seed's Table 1 (hidden 512, the SAGAN-style attention blocks computed in full).
Hyper-parameters are the `paper` preset's for the task (lr, batch, depth, MSE, z-scored inputs).

Usage (from the repository root, in a venv with torch, gymnasium==1.4.0, mujoco==3.17.0,
pysiglib and numpy):
    python bench/iteration_torch.py --expert ../shared/data/experts/Hopper-v5_trpo.npz \
        --threads 2 [--cilo target/release/cilo] [--json]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

PRESET = {  # the `paper` preset (crates/cilo/presets/paper.toml)
    "Hopper-v5": dict(lr_m=5e-3, lr_pi=1e-3, batch=512, depth=4, env="Hopper-v5"),
    "HalfCheetah-v5": dict(lr_m=1e-3, lr_pi=7e-4, batch=2048, depth=4, env="HalfCheetah-v5"),
    "Swimmer-v5": dict(lr_m=3e-3, lr_pi=7e-4, batch=1024, depth=4, env="Swimmer-v5"),
    "InvertedPendulum-v5": dict(lr_m=1e-3, lr_pi=1e-3, batch=1024, depth=4, env="InvertedPendulum-v5"),
    "Ant-v5": dict(lr_m=1e-3, lr_pi=1e-3, batch=1024, depth=2, env="Ant-v5"),
}


def build(torch, nn):
    class SelfAttention(nn.Module):
        """SAGAN-style block on a (B, C, 1) sequence, as the authors' earlier work."""

        def __init__(self, c):
            super().__init__()
            self.query_conv = nn.Conv1d(c, c // 8, 1)
            self.key_conv = nn.Conv1d(c, c // 8, 1)
            self.value_conv = nn.Conv1d(c, c, 1)
            self.gamma = nn.Parameter(torch.zeros(1))
            self.softmax = nn.Softmax(dim=-1)

        def forward(self, x):
            x = x.unsqueeze(-1)
            q = self.query_conv(x).permute(0, 2, 1)
            k = self.key_conv(x)
            attn = self.softmax(torch.bmm(q, k))
            v = self.value_conv(x)
            out = torch.bmm(v, attn.permute(0, 2, 1))
            return (self.gamma * out + x).squeeze(-1)

    class AttentionMlp(nn.Module):
        def __init__(self, i, o, h=512):
            super().__init__()
            self.input = nn.Linear(i, h)
            self.fc = nn.Linear(h, h)
            self.attention = SelfAttention(h)
            self.fc2 = nn.Linear(h, h)
            self.attention2 = SelfAttention(h)
            self.fc3 = nn.Linear(h, h)
            self.fc4 = nn.Linear(h, h)
            self.output = nn.Linear(h, o)

        def forward(self, x):
            t = torch.tanh
            x = t(self.input(x))
            x = self.attention(t(self.fc(x)))
            x = self.attention2(t(self.fc2(x)))
            x = t(self.fc3(x))
            x = t(self.fc4(x))
            return self.output(x)

    class Discriminator(nn.Module):
        def __init__(self, i, h=512):
            super().__init__()
            self.input = nn.Linear(i, h)
            self.fc = nn.Linear(h, h)
            self.fc2 = nn.Linear(h, h)
            self.output = nn.Linear(h, 2)
            self.drop = nn.Dropout(0.5)

        def forward(self, x):
            t = torch.tanh
            x = t(self.input(x))
            x = self.drop(t(self.fc(x)))
            x = self.drop(t(self.fc2(x)))
            return self.output(x)

    return AttentionMlp, Discriminator


def collect_random(env_id, steps, seed):
    import gymnasium as gym

    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    s, _ = env.reset(seed=seed)
    S, A, N, R, rets, ret = [], [], [], [], [], 0.0
    for _ in range(steps):
        a = rng.uniform(env.action_space.low, env.action_space.high)
        n, r, term, trunc, _ = env.step(a)
        S.append(s), A.append(a), N.append(n)
        ret += r
        s = n
        if term or trunc:
            rets.append(ret)
            ret = 0.0
            s, _ = env.reset()
    return np.array(S), np.array(A), np.array(N), float(np.mean(rets))


def python_iteration(args):
    import gymnasium as gym
    import pysiglib
    import torch
    from torch import nn

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    p = PRESET[args.env]
    AttentionMlp, Discriminator = build(torch, nn)
    ex = np.load(args.expert)
    es, en = ex["states"].astype(np.float32), ex["next_states"].astype(np.float32)
    starts = ex["episode_starts"].astype(bool)
    if args.random:
        r = np.load(args.random)
        rs, ra, rn = r["states"], r["actions"], r["next_states"]
    else:
        rs, ra, rn, _ = collect_random(p["env"], 50000, 0)
    rs, ra, rn = rs.astype(np.float32), ra.astype(np.float32), rn.astype(np.float32)
    d, a = es.shape[1], ra.shape[1]
    allst = np.concatenate([rs, es])
    mean, std = allst.mean(0), np.maximum(allst.std(0), 1e-6)
    z = lambda x: (x - mean) / std  # noqa: E731
    bounds = gym.make(p["env"]).action_space
    lo, hi = torch.tensor(bounds.low, dtype=torch.float32), torch.tensor(bounds.high, dtype=torch.float32)

    # Expert signatures: computed once, before the loop (not timed).
    ends = list(np.flatnonzero(starts)[1:]) + [len(es)]
    paths = []
    b = 0
    for e in ends:
        paths.append(np.concatenate([ex["states"][b:e], ex["next_states"][e - 1 : e]]).astype(np.float64))
        b = e
    expert_sigs = np.stack([pysiglib.sig(pth, p["depth"]).reshape(-1)[1:] for pth in paths]).astype(np.float32)

    m = AttentionMlp(2 * d, a)
    pi = AttentionMlp(d, a)
    D = Discriminator(expert_sigs.shape[1])
    opt_m = torch.optim.Adam(m.parameters(), lr=p["lr_m"])
    opt_pi = torch.optim.Adam(pi.parameters(), lr=p["lr_pi"])
    opt_d = torch.optim.Adam(D.parameters(), lr=1e-3)
    mse, ce = nn.MSELoss(), nn.CrossEntropyLoss()
    times = {}

    # 1. M: one pass over I_pre.train, then sigma on I_pre.val.
    t0 = time.perf_counter()
    x = torch.tensor(np.concatenate([z(rs[:35000]), z(rn[:35000])], 1))
    y = torch.tensor(ra[:35000])
    m.train()
    for idx in torch.randperm(len(x)).split(p["batch"]):
        opt_m.zero_grad()
        loss = mse(m(x[idx]), y[idx])
        loss.backward()
        opt_m.step()
    m.eval()
    with torch.no_grad():
        xv = torch.tensor(np.concatenate([z(rs[35000:]), z(rn[35000:])], 1))
        sigma = ((m(xv) - torch.tensor(ra[35000:])) ** 2).mean(0)
    times["secs_m"] = time.perf_counter() - t0

    # 2-3. Label the expert, train pi with exploration (pairs repeated 10 times).
    t0 = time.perf_counter()
    with torch.no_grad():
        labels = m(torch.tensor(np.concatenate([z(es), z(en)], 1)))
    xs = torch.tensor(z(es)).repeat(10, 1)
    ys = labels.repeat(10, 1)
    ys = torch.max(torch.min(ys + torch.randn_like(ys) * sigma, hi), lo)
    pi.train()
    for idx in torch.randperm(len(xs)).split(p["batch"]):
        opt_pi.zero_grad()
        loss = mse(pi(xs[idx]), ys[idx]) * 100
        loss.backward()
        for q in pi.parameters():
            q.grad.data.clamp_(-1, 1)
        opt_pi.step()
    times["secs_pi"] = time.perf_counter() - t0

    # 4. 50 episodes, one env, one forward per step.
    t0 = time.perf_counter()
    pi.eval()
    env = gym.make(p["env"])
    episodes = []
    for e in range(50):
        s, _ = env.reset(seed=e)
        states = [s]
        while True:
            with torch.no_grad():
                act = pi(torch.tensor(z(s.astype(np.float32)))[None])[0].clamp(lo, hi).numpy()
            s, r, term, trunc, _ = env.step(act)
            states.append(s)
            if term or trunc:
                break
        episodes.append(np.array(states, dtype=np.float64))
    times["secs_rollout"] = time.perf_counter() - t0
    steps = sum(len(e) - 1 for e in episodes)

    # 5. Signatures of the agent episodes, then one pass of D at batch 4.
    t0 = time.perf_counter()
    agent_sigs = np.stack([pysiglib.sig(e, p["depth"]).reshape(-1)[1:] for e in episodes]).astype(np.float32)
    pick = np.random.default_rng(0).integers(0, len(expert_sigs), 50)
    xd = torch.tensor(np.concatenate([agent_sigs, expert_sigs[pick]]))
    yd = torch.cat([torch.zeros(50), torch.ones(50)]).long()
    D.train()
    for idx in torch.randperm(100).split(4):
        opt_d.zero_grad()
        loss = ce(D(xd[idx]), yd[idx])
        loss.backward()
        opt_d.step()
    times["secs_d"] = time.perf_counter() - t0
    times["secs_total"] = sum(times.values())
    times["rollout_steps"] = steps
    times["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return times


def rust_iteration(args):
    cmd = [args.cilo, "bench", "iteration", "--env", args.env, "--expert", args.expert,
           "--iterations", "1", "--threads", str(args.threads), "--json"]
    if args.random:
        cmd += ["--random", args.random]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="Hopper-v5", choices=sorted(PRESET))
    ap.add_argument("--expert", required=True)
    ap.add_argument("--random", help="random pool .npz (experts layout); collected when left out")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cilo", help="path to the cilo binary, to time it in the same run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not args.random:
        # Collect once and give both sides the same pool.
        rs, ra, rn, rr = collect_random(PRESET[args.env]["env"], 50000, 0)
        tmp = os.path.join(tempfile.mkdtemp(), "random.npz")
        starts = np.zeros(len(rs), bool)
        starts[0] = True
        starts[1:] = np.any(rs[1:] != rn[:-1], axis=1)
        np.savez(tmp, states=rs, actions=ra, next_states=rn, starts=starts, random=rr, std=0.0)
        args.random = tmp
    py = python_iteration(args)
    rows = {"pytorch": py}
    if args.cilo:
        rows["cilo"] = rust_iteration(args)
    if args.json:
        print(json.dumps(rows))
        return
    phases = ["secs_m", "secs_pi", "secs_rollout", "secs_d", "secs_total"]
    print(f"{args.env}, paper preset, one iteration, {args.threads} threads")
    print(f"{'phase':<14}{'PyTorch s':>12}" + (f"{'cilo s':>10}{'ratio':>8}" if args.cilo else ""))
    for ph in phases:
        line = f"{ph:<14}{py[ph]:>12.3f}"
        if args.cilo:
            c = rows["cilo"][ph]
            line += f"{c:>10.3f}{py[ph] / max(c, 1e-9):>8.2f}"
        print(line)
    print(f"rollout steps: PyTorch {py['rollout_steps']}" + (f", cilo {rows['cilo']['rollout_steps']}" if args.cilo else ""))
    if args.cilo:
        per_py = py["secs_rollout"] / max(py["rollout_steps"], 1)
        per_c = rows["cilo"]["secs_rollout"] / max(rows["cilo"]["rollout_steps"], 1)
        print(f"rollout time per step: PyTorch {per_py * 1e6:.0f} us, cilo {per_c * 1e6:.1f} us, ratio {per_py / per_c:.1f}")
        # The policies differ (fresh initialisations), so their episodes differ in length: the
        # like-for-like total counts the rollouts at cilo's per-step cost over PyTorch's steps.
        adj = rows["cilo"]["secs_total"] - rows["cilo"]["secs_rollout"] + per_c * py["rollout_steps"]
        print(f"total with rollouts at equal steps: PyTorch {py['secs_total']:.2f} s, cilo {adj:.2f} s, ratio {py['secs_total'] / adj:.2f}")
    print(f"peak memory: PyTorch {py['peak_mb']:.0f} MB" + (f", cilo {rows['cilo']['peak_mb']:.0f} MB" if args.cilo else ""))


if __name__ == "__main__":
    sys.exit(main())
