# Usage: .venv/bin/python scripts/python/clip_bias.py EXPERT.npz SIGMA[,SIGMA...] [DRAWS]
# (e.g. ../shared/data/experts/HalfCheetah-v5_sac.npz 0.057,0.03,0.015). Needs numpy only.
#
# How much pi's targets shrink when they are clipped to the action box (`pi.target_bounds =
# "clip"`, the paper; crates/cilo/src/algo/steps.rs::policy_targets). Each target is the label
# plus Normal(0, sigma) noise, clipped to [-1, 1]; pi learns with the mean squared error, so it
# learns the targets' mean. With the expert's own actions as the labels, for each sigma it prints
# the share of the expert's entries within 0.01 of a bound, the root mean square of the clipped
# targets' means per action dimension over the expert's, and the mean shift towards 0 of the
# entries at a bound. DRAWS (default 200) noisy targets per entry.
import sys

import numpy as np

path = sys.argv[1]
sigmas = [float(s) for s in sys.argv[2].split(",")]
draws = int(sys.argv[3]) if len(sys.argv) > 3 else 200
a = np.load(path)["actions"]
rng = np.random.default_rng(0)
at_bound = np.abs(a) > 0.99
print(f"{path}: {a.shape[0]} transitions, {a.shape[1]} action dimensions")
print(f"entries within 0.01 of a bound: {at_bound.mean():.3f}")
rms = np.sqrt((a**2).mean(0))
for s in sigmas:
    mean = np.zeros_like(a)
    for _ in range(draws):
        mean += np.clip(a + s * rng.standard_normal(a.shape), -1.0, 1.0)
    mean /= draws
    ratio = np.sqrt((mean**2).mean(0)) / rms
    shift = (np.abs(a) - np.abs(mean))[at_bound].mean() if at_bound.any() else float("nan")
    print(
        f"sigma {s:.3f}: RMS of the clipped targets' means / the expert's, per dimension "
        f"{np.array2string(ratio, precision=4)}; shift at a bound {shift:.4f}"
    )
