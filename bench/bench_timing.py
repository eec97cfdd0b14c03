"""Timing benchmark: toppra + ruckig on 60 s of 29-joint g1 motion.

    python bench/bench_timing.py [--no-demos]

Per motion (dense at 30 Hz; key frames every 0.5 s of the same motion):

* wall time of the timing stage (``time_segment`` + ``sample`` at 100 Hz,
  warm: imports excluded) against the motion's duration (target >= 50x);
* default tempo: output duration vs demonstrated;
* fastest mode: output duration vs toppra's time-optimal duration for the
  same path and hard limits (same grid, no jerk limit; target within 5%) and
  vs uniform time scaling (one global factor set by the slowest joint;
  target >= 1.5x shorter);
* the worst limit ratio per kind over all samples, reported states and
  finite differences (must be <= 1);
* the largest deviation of the jerk-limited output from toppra's reference.

With the bundled demos (``library/demos/*.bvh`` retargeted onto g1) the
fastest-mode figures are repeated per demo.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mscript.robots import load_robot  # noqa: E402
from mscript.timing import Limits, sample, time_segment, worst_ratios  # noqa: E402
from mscript.timing.parameterize import toppra_optimal_duration, uniform_scaling_duration  # noqa: E402


def smooth_walk(g1, limits, T=60.0, hz=30.0, amp=0.5, seed=0):
    """A smooth random walk through 29-joint postures (sums of random sines),
    at rest at both ends, within 90% of each joint's range."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(T * hz) + 1) / hz
    q = np.tile(g1.standing_q, (len(t), 1)).astype(float)
    for j in range(limits.n_joints):
        for k in range(4):
            f = rng.uniform(0.05, 0.5)
            q[:, j] += amp * rng.uniform(0.02, 0.2) / (1 + k) * np.sin(2 * np.pi * f * t + rng.uniform(0, 6.3))
    w = np.clip(np.minimum(t, T - t) / 1.0, 0, 1)
    w = w * w * (3 - 2 * w)
    q = g1.standing_q + (q - g1.standing_q) * w[:, None]
    mid = 0.5 * (limits.q_min + limits.q_max)
    half = 0.5 * (limits.q_max - limits.q_min) * 0.9
    return np.clip(q, mid - half, mid + half), t


def run(name, q, t, limits, rate=100.0):
    t0 = time.perf_counter()
    seg = time_segment(q, t, limits, label=name)
    traj = sample([seg], limits, rate)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    seg_f = time_segment(q, t, limits, fastest=True, label=name)
    traj_f = sample([seg_f], limits, rate)
    wall_f = time.perf_counter() - t0
    opt = toppra_optimal_duration(q, t, limits)
    uni = uniform_scaling_duration(q, t, limits)
    r = worst_ratios(traj, limits)
    rf = worst_ratios(traj_f, limits)
    dev = max(s["max_deviation"] for s in traj.meta["timing"]["segments"])
    dev_f = max(s["max_deviation"] for s in traj_f.meta["timing"]["segments"])
    print(f"\n{name}: {len(t)} postures, {t[-1] - t[0]:.1f} s demonstrated, {limits.n_joints} joints")
    print(f"  default : {traj.duration:7.2f} s ({traj.duration / (t[-1] - t[0]):.3f}x demonstrated), "
          f"{len(seg.slowdowns)} slow-downs; timing stage {wall:.3f} s = {traj.duration / wall:.0f}x "
          f"faster than the motion")
    print(f"  fastest : {traj_f.duration:7.2f} s; toppra optimal {opt:.2f} s -> {traj_f.duration / opt:.3f}x; "
          f"uniform scaling {uni:.2f} s -> {uni / traj_f.duration:.2f}x shorter; stage {wall_f:.3f} s "
          f"= {traj_f.duration / wall_f:.0f}x")
    print("  worst limit ratio (default / fastest): " + ", ".join(
        f"{k} {r[k]:.4f}/{rf[k]:.4f}" for k in ("position", "velocity", "acceleration", "jerk")))
    print(f"  largest deviation from the toppra reference: {dev:.4f} / {dev_f:.4f} rad")
    return traj_f.duration / opt, uni / traj_f.duration, max(max(r.values()), max(rf.values()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-demos", action="store_true", help="skip the bundled demos")
    args = ap.parse_args()
    g1 = load_robot("g1")
    limits = Limits.from_robot(g1)
    # warm up: imports of toppra (matplotlib), scipy.interpolate, ruckig
    q, t = smooth_walk(g1, limits, T=2.0)
    sample([time_segment(q, t, limits)], limits)
    q, t = smooth_walk(g1, limits)
    run("synthetic dense 30 Hz", q, t, limits)
    keys = np.arange(0, len(t), 15)
    run("synthetic key frames every 0.5 s", q[keys], t[keys], limits)
    if args.no_demos:
        return
    try:
        from mscript.demos import read_demo
        from mscript.retarget import retarget
    except ImportError as exc:
        print(f"\n(bundled demos skipped: {exc})")
        return
    folder = Path(__file__).resolve().parents[1] / "library" / "demos"
    print("\nbundled demos, fastest mode (retargeted onto g1):")
    for path in sorted(folder.glob("*.bvh")):
        try:
            jp = retarget(read_demo(path), g1)
            ratio, uni, worst = run(path.stem, jp.q, jp.times, limits)
        except Exception as exc:  # noqa: BLE001 - benchmark: report and go on
            print(f"  {path.stem}: skipped ({exc})")


if __name__ == "__main__":
    main()
