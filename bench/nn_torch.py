#!/usr/bin/env python3
"""Times M, pi and D in PyTorch and runs `cilo bench nn --json` for the same cases; prints ratios.

    python bench/nn_torch.py --threads 2 [--cilo target/release/cilo] [--reps 15] [--skip-d]

Networks are the seed's full architecture (Table 1): M and pi with both SAGAN self-attention
blocks (faithful query/key/softmax path), D 512 wide with dropout 0.5 on HalfCheetah's depth-4
signature (88,740 inputs). Each training case is forward + backward + Adam step (L1 x100 with the
authors' gradient clamp for M and pi, cross-entropy for D), median of `--reps` runs after warm-up.
Needs torch (not in CI).
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import warnings

import torch
import torch.nn as nn

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts", "fixtures"))
from make_nn_fixtures import AttentionMlp, Discriminator  # noqa: E402

D_INPUT = 17 + 17**2 + 17**3 + 17**4


def median(xs):
    xs = sorted(xs)
    n = len(xs)
    return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])


def time_train(model, x, y, crit, scale, clamp, reps):
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()

    def step():
        opt.zero_grad()
        loss = scale * crit(model(x), y)
        loss.backward()
        if clamp:
            for p in model.parameters():
                p.grad.data.clamp_(-1, 1)
        opt.step()

    for _ in range(3):
        step()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        step()
        ts.append((time.perf_counter() - t0) * 1e3)
    return median(ts)


def time_infer(model, x, inner, reps):
    """Median ms of one eval-mode forward pass of `x`, over reps x 10 timings of `inner` calls."""
    with torch.no_grad():
        for _ in range(50):
            model(x)
        ts = []
        for _ in range(reps * 10):
            t0 = time.perf_counter()
            for _ in range(inner):
                model(x)
            ts.append((time.perf_counter() - t0) * 1e3 / inner)
    return median(ts)


def torch_cases(args):
    torch.manual_seed(0)
    out = {}
    b, sd, ad = 1024, 11, 3
    m = AttentionMlp(2 * sd, ad, 512)
    out["m_train_b1024"] = time_train(m, torch.randn(b, 2 * sd), torch.randn(b, ad), nn.L1Loss(), 100.0, True, args.reps)
    del m
    pi = AttentionMlp(sd, ad, 512)
    xs = torch.randn(b, sd)
    out["pi_train_b1024"] = time_train(pi, xs, torch.randn(b, ad), nn.L1Loss(), 100.0, True, args.reps)
    pi.eval()
    for name, rows, inner in (("pi_infer_b1", 1, 100), ("pi_infer_b50", 50, 10)):
        out[name] = time_infer(pi, xs[:rows], inner, args.reps)
    # PyTorch's own int8 path for CPU inference, the peer of cilo's `int8` predictor: dynamic
    # quantisation of every Linear (int8 weights, activations quantised on each call).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        q = torch.ao.quantization.quantize_dynamic(pi, {nn.Linear}, dtype=torch.qint8)
        out["pi_infer_b1_torch_dynamic_int8"] = time_infer(q, xs[:1], 100, args.reps)
    del pi
    if not args.skip_d:
        d = Discriminator(D_INPUT, 2, 512, False, 0.5)
        x = torch.randn(4, D_INPUT)
        y = torch.tensor([0, 1, 0, 1])
        out["d_train_b4_halfcheetah_k4"] = time_train(d, x, y, nn.CrossEntropyLoss(), 1.0, False, min(args.reps, 10))
        del d
    out["_vmhwm_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--cilo", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "cilo"))
    ap.add_argument("--skip-d", action="store_true")
    ap.add_argument("--rust-args", default="", help="extra arguments for `cilo bench nn`")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cmd = [args.cilo, "bench", "nn", "--json", "--threads", str(args.threads), "--reps", str(args.reps)]
    if args.skip_d:
        cmd.append("--skip-d")
    cmd += args.rust_args.split()
    rust = {}
    extra = {}
    for line in subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines():
        o = json.loads(line)
        rust[o["case"]] = o["median_ms"]
        extra[o["case"]] = {k: v for k, v in o.items() if k not in ("case", "median_ms")}
    tr = torch_cases(args)
    print(f"threads {args.threads}, load {os.getloadavg()[0]:.2f}, torch {torch.__version__}")
    print(f"{'case':<28} {'rust ms':>10} {'torch ms':>10} {'rust/torch':>10}")
    for case, t in tr.items():
        if case.startswith("_") or case.startswith("pi_infer_b1_torch_"):
            continue
        r = rust.get(case, float("nan"))
        print(f"{case:<28} {r:>10.4f} {t:>10.4f} {r / t:>10.3f}")
    # Cases only cilo has: the low-latency single-state predictor, against PyTorch's one state.
    for case, r in rust.items():
        if case not in tr and case.startswith("pi_infer_b1_"):
            # Against PyTorch's f32 call, and the int8 predictor also against PyTorch's int8.
            peers = ["pi_infer_b1"] + (["pi_infer_b1_torch_dynamic_int8"] if "int8" in case else [])
            for peer in peers:
                t = tr[peer]
                print(f"{case:<28} {r:>10.4f} {t:>10.4f} {r / t:>10.3f}  (torch: {peer})")
    for case, e in extra.items():
        if e:
            print(f"rust {case}: {e}")
    print(f"torch peak RSS {tr['_vmhwm_mb']:.0f} MB")


if __name__ == "__main__":
    main()
