"""Timing benchmark: on-path, jerk-limited timing of 29-joint g1 motion.

    python bench/bench_timing.py [--no-demos] [--no-synthetic]

Per motion (a synthetic 60 s smooth walk at 30 Hz and as key frames every
0.5 s; the bundled demos ``library/demos/*.bvh`` retargeted onto g1):

* the timing stage's speed: motion duration / wall time of ``time_segment`` +
  ``sample`` at 100 Hz, warm (imports excluded), the least of
  ``SPEED_REPEATS`` runs, default and fastest mode (target >= 50x);
* default mode: output duration vs demonstrated;
* fastest mode vs the time-optimal duration for the same path and hard
  velocity/acceleration limits, no jerk limit (target within 5%), on five
  grids: toppra on the default grid, on the finer grid ``refine_grid`` makes,
  mscript's reachability pass (toppra's durations, tested) on that grid split
  in ``FASTEST_SPLIT`` (the grid fastest mode plans on), toppra on its own
  automatic grid, and mscript's
  reachability pass on the default grid split 32 times ("converged": the
  continuous optimum within ~0.3%, the lowest of the four); vs
  ``jerk_bound_duration`` on that converged grid (the same with the path's
  own jerk ``q''' sd^3`` within the jerk limit: about what the jerk limit
  alone forces); and uniform time scaling / fastest (target >= 1.5x);
* the rounds of the check-and-lower loop, default / fastest;
* the worst limit ratio per kind (position: how far into the range; velocity,
  acceleration, jerk: reported states and finite differences), <= 1;
* the largest distance from the output samples to the planned path (rad),
  measured geometrically (projection on a dense polyline of the path);
* fastest mode's exact jerk *between* the samples (the planned ``s(t)`` at
  ``BETWEEN_RATE``, worst ratio over joints): not checked by the planner,
  not written (the output is the samples), reported so that a change which
  gains time there shows it.

Measured (docs/timing.md has the table; 2 cores, ~1-5 min; 13 Dec 16:18
UTC, the paths of the committed retargeting, fastest mode's looser first
caps): fastest mode 1.000-1.056x the optimum on the refined grid on the
demos (raise_left 1.056 misses; heart 1.048, infinity 1.036, boxing 1.040;
before those caps 1.001-1.065x, heart, infinity and raise_left over),
1.018-1.071x the optimum on that grid split in two (the grid it plans on),
1.029-1.082x the converged optimum, 0.91-1.04x toppra's on the default
grid; toppra on its own grid fails on raise_left; the jerk bound alone is
1.007-1.049x the converged optimum; uniform / fastest 2.15-3.43x on the
demos, 2.75x and 1.35x on the synthetic motions; default / demonstrated
1.00-1.09x except boxing and the dances (1.37-1.62x, velocity and
acceleration bound), unchanged; stage speed 54x on the 60 s synthetic path
in fastest mode (the slowest case; 53x against 58x before those caps, CPU
min of 5), 66x and up otherwise; every worst ratio <= 1; path deviation
<= 3.6e-05 rad; fastest mode's jerk between samples 2.4-5.0x the limit
(before those caps 1.02-1.90x).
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
from mscript.timing import Limits, path_deviation, sample, time_segment, worst_ratios  # noqa: E402
from mscript.timing.parameterize import (FASTEST_SPLIT, jerk_bound_duration,  # noqa: E402
                                         toppra_optimal_duration, uniform_scaling_duration)


#: The converged reference: every grid interval split in this many (about 1 ms
#: of demonstrated time on 30 Hz mocap; within 0.3% of 64 on the demos).
CONVERGED_SPLIT = 32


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


#: Rate (Hz) at which fastest mode's exact jerk between the samples is measured.
BETWEEN_RATE = 4000.0


def jerk_between(seg) -> float:
    """Worst ``|jerk| / j_max`` of the planned timing of a path segment at
    :data:`BETWEEN_RATE`, over the moving joints."""
    timer = seg.evaluate.timer
    T = timer.timing.duration
    tt = np.linspace(0.0, T, int(T * BETWEEN_RATE) + 1)
    return max(float((np.abs(timer.analytic(chunk)[3]) / timer.j_max[:, None]).max())
               for chunk in np.array_split(tt, max(1, len(tt) // 20000)))


#: The stage's wall time is the least of this many runs (the machine is shared:
#: one run can take 3x another).
SPEED_REPEATS = 3


def timed(q, t, limits, fastest, name, rate):
    best = float("inf")
    for _ in range(SPEED_REPEATS):  # the same input gives the same output: keep the last
        t0 = time.perf_counter()
        seg = time_segment(q, t, limits, fastest=fastest, label=name)
        traj = sample([seg], limits, rate)
        best = min(best, time.perf_counter() - t0)
    return seg, traj, best


def run(name, q, t, limits, rate=100.0):
    seg, traj, wall = timed(q, t, limits, False, name, rate)
    seg_f, traj_f, wall_f = timed(q, t, limits, True, name, rate)
    try:
        opt = toppra_optimal_duration(q, t, limits)
        opt_by = "toppra"
    except Exception:  # noqa: BLE001 - toppra may find none; ours is the same discretization
        opt = toppra_optimal_duration(q, t, limits, solver="own")
        opt_by = "own solver (toppra found none)"
    try:
        opt_r = toppra_optimal_duration(q, t, limits, refined=True)
    except Exception:  # noqa: BLE001
        opt_r = toppra_optimal_duration(q, t, limits, solver="own", refined=True)
    # the grid fastest mode plans on: the refined grid split in FASTEST_SPLIT
    opt_s = toppra_optimal_duration(q, t, limits, solver="own", refined=True, subdivide=FASTEST_SPLIT)
    try:
        opt_a = toppra_optimal_duration(q, t, limits, automatic_grid=True)
    except Exception:  # noqa: BLE001
        opt_a = float("nan")
    opt_c = toppra_optimal_duration(q, t, limits, solver="own", subdivide=CONVERGED_SPLIT)
    jb = jerk_bound_duration(q, t, limits, subdivide=CONVERGED_SPLIT)
    uni = uniform_scaling_duration(q, t, limits)
    r = worst_ratios(traj, limits)
    rf = worst_ratios(traj_f, limits)
    dev = path_deviation(traj, seg, traj.meta["timing"]["segments"][0])
    dev_f = path_deviation(traj_f, seg_f, traj_f.meta["timing"]["segments"][0])
    jbetween = jerk_between(seg_f)
    demo = float(t[-1] - t[0])
    print(f"\n{name}: {len(t)} postures, {demo:.1f} s demonstrated, {limits.n_joints} joints, "
          f"{seg.info['flattened_knots']} knots flattened (spline overshoot {seg.info['spline_overshoot']:.3f} rad)")
    print(f"  default : {traj.duration:7.2f} s ({traj.duration / demo:.3f}x demonstrated), "
          f"{len(seg.slowdowns)} slow-downs; stage {wall:.3f} s = {traj.duration / wall:.0f}x faster than the motion")
    print(f"  fastest : {traj_f.duration:7.2f} s; optimal ({opt_by}) {opt:.2f} s -> {traj_f.duration / opt:.3f}x "
          f"(on the refined grid {opt_r:.2f} s -> {traj_f.duration / opt_r:.3f}x; "
          f"on that grid split in {FASTEST_SPLIT}, which fastest mode plans on, {opt_s:.2f} s -> "
          f"{traj_f.duration / opt_s:.3f}x; "
          f"on toppra's automatic grid {opt_a:.2f} s -> {traj_f.duration / opt_a:.3f}x; "
          f"converged {opt_c:.2f} s -> {traj_f.duration / opt_c:.3f}x); "
          f"jerk bound {jb:.2f} s ({jb / opt_c:.3f}x converged) -> {traj_f.duration / jb:.3f}x; "
          f"uniform {uni:.2f} s -> {uni / traj_f.duration:.2f}x shorter; stage {wall_f:.3f} s "
          f"= {traj_f.duration / wall_f:.0f}x")
    print("  worst limit ratio (default / fastest): " + ", ".join(
        f"{k} {r[k]:.4f}/{rf[k]:.4f}" for k in ("position", "velocity", "acceleration", "jerk")))
    print(f"  largest distance from the path: {dev:.2e} / {dev_f:.2e} rad; fastest mode's jerk between "
          f"samples (exact, {BETWEEN_RATE:.0f} Hz, not written): {jbetween:.2f}x the limit")
    return {"name": name, "speed": min(traj.duration / wall, traj_f.duration / wall_f),
            "default": traj.duration / demo, "opt": traj_f.duration / opt, "opt_r": traj_f.duration / opt_r,
            "opt_s": traj_f.duration / opt_s,
            "opt_a_cell": (f"{traj_f.duration / opt_a:.3f}" if 0.5 < opt_a / opt_c < 2.0
                           else f"fails (toppra {opt_a:.1f} s)"),
            "opt_c": traj_f.duration / opt_c,
            "jb": traj_f.duration / jb, "rounds": (seg.info["rounds"], seg_f.info["rounds"]),
            "jb_opt": jb / opt_c, "uni": uni / traj_f.duration,
            "worst": {k: max(r[k], rf[k]) for k in r}, "dev": max(dev, dev_f), "between": jbetween}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-demos", action="store_true", help="skip the bundled demos")
    ap.add_argument("--no-synthetic", action="store_true", help="skip the synthetic motions")
    args = ap.parse_args()
    g1 = load_robot("g1")
    limits = Limits.from_robot(g1)
    q, t = smooth_walk(g1, limits, T=2.0)
    sample([time_segment(q, t, limits)], limits)  # warm up (ruckig, numpy)
    rows = []
    if not args.no_synthetic:
        q, t = smooth_walk(g1, limits)
        rows.append(run("synthetic dense 30 Hz", q, t, limits))
        keys = np.arange(0, len(t), 15)
        rows.append(run("synthetic key frames every 0.5 s", q[keys], t[keys], limits))
    if not args.no_demos:
        from mscript.demos import read_demo
        from mscript.retarget import retarget

        folder = Path(__file__).resolve().parents[1] / "library" / "demos"
        for path in sorted(folder.glob("*.bvh")):
            try:
                jp = retarget(read_demo(path), g1)
                rows.append(run(path.stem, jp.q, jp.times, limits))
            except Exception as exc:  # noqa: BLE001 - benchmark: report and go on
                print(f"\n{path.stem}: skipped ({exc})")
    print("\n| motion | stage speed | default / demonstrated | fastest / toppra optimal | same, refined grid "
          f"| same, refined grid split in {FASTEST_SPLIT} | same, toppra's grid | same, converged "
          "| fastest / jerk bound | jerk bound / converged "
          "| uniform / fastest | rounds | worst v / a / j | position | path deviation (rad) "
          "| fastest, jerk between samples |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        w = r["worst"]
        print(f"| {r['name']} | {r['speed']:.0f}x | {r['default']:.3f} | {r['opt']:.3f} | {r['opt_r']:.3f} | "
              f"{r['opt_s']:.3f} | "
              f"{r['opt_a_cell']} | {r['opt_c']:.3f} | {r['jb']:.3f} | "
              f"{r['jb_opt']:.3f} | {r['uni']:.2f} | {r['rounds'][0]} / {r['rounds'][1]} | "
              f"{w['velocity']:.3f} / {w['acceleration']:.3f} / "
              f"{w['jerk']:.3f} | {w['position']:.4f} | {r['dev']:.1e} | {r['between']:.2f} |")


if __name__ == "__main__":
    main()
