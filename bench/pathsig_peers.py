#!/usr/bin/env python3
"""Time pysiglib 4.x and iisignature 0.24 on the path-signature workloads W1-W5, run the Rust
side (`cilo bench sig --json`) in the same run, and print a table of ratios.

Setup (once):
    python3 -m venv /work/venv-pathsig
    /work/venv-pathsig/bin/pip install numpy wheel setuptools "pysiglib>=4,<5"
    /work/venv-pathsig/bin/pip install --no-build-isolation iisignature==0.24

Run from the repository root:
    /work/venv-pathsig/bin/python bench/pathsig_peers.py [--threads 1,2] [--reps 7]
        [--rust-bin target/release/cilo] [--rust-example] [--no-iisignature] [--rounds 3]

By default the Rust side is `cargo run --release -p cilo-cli -- bench sig --json --threads T`;
`--rust-bin PATH` runs an already built `cilo` binary instead, and `--rust-example` runs
`cargo run --release -p pathsig --example sigbench -- T REPS` (same workloads, no CLI).
Each timing is the median of `--reps` runs after one warm-up; workloads are interleaved
(Rust, then the peers, per workload) and with `--rounds R` each timing keeps its best median. Ratios are peer time / Rust
time, so a ratio above 1 means Rust is faster. The load average is printed, since the
numbers are only comparable when the machine is otherwise idle.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

WORKLOADS = [
    # name, batch, n, d, depth
    ("W1", 10, 1000, 111, 2),
    ("W2", 10, 1000, 11, 4),
    ("W3", 10, 1000, 17, 4),
    ("W4", 1000, 100, 11, 4),
    ("W5", 100, 1000, 4, 4),
]


def median_ms(fn, reps):
    fn()  # warm-up
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return ts[len(ts) // 2]


def random_paths(batch, n, d, dtype, seed):
    rng = np.random.default_rng(seed)
    steps = 0.05 * rng.standard_normal((batch, n, d))
    return np.ascontiguousarray(np.cumsum(steps, axis=1).astype(dtype))


def time_peers(args, threads_list):
    out = {}
    try:
        import pysiglib
    except ImportError:
        pysiglib = None
        print("pysiglib not installed: skipped", file=sys.stderr)
    iisignature = None
    if not args.no_iisignature:
        try:
            import iisignature
        except ImportError:
            print("iisignature not installed: skipped", file=sys.stderr)
    for name, b, n, d, k in WORKLOADS:
        if args.cases and name not in args.cases:
            continue
        for dt in ("f64", "f32"):
            x = random_paths(b, n, d, np.float64 if dt == "f64" else np.float32, 7)
            for t in threads_list:
                if pysiglib is not None:
                    ms = median_ms(lambda: pysiglib.signature(x, k, n_jobs=t), args.reps)
                    out[("pysiglib", name, dt, t)] = ms
                if iisignature is not None and t == 1:
                    reps = args.reps if b * n * d * (d ** (k - 1)) < 5e8 else max(1, args.reps // 3)
                    ms = median_ms(lambda: iisignature.sig(x, k), reps)
                    out[("iisignature", name, dt, 1)] = ms
    return out


def run_rust(args, threads):
    if args.rust_bin:
        cmd = [args.rust_bin, "bench", "sig", "--json", "--threads", str(threads),
               "--reps", str(args.reps)]
    elif args.rust_example:
        cmd = ["cargo", "run", "-q", "--release", "-p", "pathsig", "--example", "sigbench",
               "--", str(threads), str(args.reps)]
        if args.cases:
            cmd.append(",".join(args.cases))
    else:
        cmd = ["cargo", "run", "-q", "--release", "-p", "cilo-cli", "--", "bench", "sig",
               "--json", "--threads", str(threads), "--reps", str(args.reps)]
    if args.cases and not args.rust_example:
        cmd += ["--cases", ",".join(args.cases)]
    print("running:", " ".join(cmd), file=sys.stderr)
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    rows = {}
    for line in res.stdout.splitlines():
        line = line.strip()
        if line.startswith("{"):
            r = json.loads(line)
            rows[(r["case"], r["dtype"], int(r["threads"]))] = float(r["median_ms"])
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--cases", default="", help="comma-separated subset, e.g. W1,W2")
    ap.add_argument("--rust-bin", default=None, help="path to a built cilo binary")
    ap.add_argument("--rust-example", action="store_true",
                    help="use the pathsig sigbench example instead of the CLI")
    ap.add_argument("--no-iisignature", action="store_true")
    ap.add_argument("--rounds", type=int, default=1,
                    help="repeat everything and keep each timing's best median (less noise)")
    args = ap.parse_args()
    wanted = [c for c in args.cases.split(",") if c]
    threads_list = [int(t) for t in args.threads.split(",")]

    print(f"load average before: {os.getloadavg()}", file=sys.stderr)
    rust, peers = {}, {}
    best = lambda d, k, v: d.__setitem__(k, min(v, d.get(k, float("inf"))))
    for _ in range(args.rounds):
        # Interleaved per workload, so that Rust and its peers see the same machine load.
        for name, *_ in WORKLOADS:
            if wanted and name not in wanted:
                continue
            args.cases = [name]
            for t in threads_list:
                for k, v in run_rust(args, t).items():
                    best(rust, k, v)
            for k, v in time_peers(args, threads_list).items():
                best(peers, k, v)
    print(f"load average after: {os.getloadavg()}", file=sys.stderr)

    hdr = f"{'case':<4} {'dtype':<5} {'thr':>3} {'rust_ms':>9} {'pysiglib_ms':>11} " \
          f"{'iisig_ms':>9} {'pysiglib/rust':>13} {'iisig/rust':>10}"
    print(hdr)
    print("-" * len(hdr))
    for name, *_ in WORKLOADS:
        for dt in ("f64", "f32"):
            for t in threads_list:
                r = rust.get((name, dt, t))
                if r is None:
                    continue
                p = peers.get(("pysiglib", name, dt, t))
                i = peers.get(("iisignature", name, dt, t))
                fmt = lambda v: f"{v:.2f}" if v is not None else "-"
                ratio = lambda v: f"{v / r:.2f}" if v is not None else "-"
                print(f"{name:<4} {dt:<5} {t:>3} {r:>9.2f} {fmt(p):>11} {fmt(i):>9} "
                      f"{ratio(p):>13} {ratio(i):>10}")


if __name__ == "__main__":
    main()
