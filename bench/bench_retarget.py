"""Retargeting benchmark: speed and fidelity on every BVH clip, g1 and talos.

    python bench/bench_retarget.py [--quick]

Per clip and robot: frames, x real time (clip duration / wall time of
``retarget.solve``, one core, no cache, warm), mean and 95th percentile wrist
error (fraction of the robot's arm length), mean elbow direction error
(degrees), worst joint-limit overshoot (must be 0), largest joint step
between frames and whether it is within velocity limit x frame time.

On the Bandai wave, raise and guide clips a reference runs side by side:
per-frame ``scipy.optimize.least_squares`` with the joint limits as bounds,
the same wrist + elbow targets and residual, several starts on the first
frame, warm-started after (no velocity bound). Ratios are printed against
the targets: mean wrist <= 1.25x reference, p95 <= 1.5x, elbow <= 10 deg.
Columns "free": our solver with the velocity bound lifted (the reference has
none), to show how much of any gap the robot's velocity limit explains: where
"free" meets the targets and the bounded solver does not, the gap is the
price of the velocity limit (the bounded path is the best step-bounded one,
to within its linearization: see docs/retargeting.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mscript.demos import read_demo  # noqa: E402
from mscript.retarget import RetargetOptions, normalize, solve  # noqa: E402
from mscript.retarget.ik import _arm_errors, _starts, arm_problem  # noqa: E402
from mscript.robots import load_robot  # noqa: E402

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos"
REFERENCE_CLIPS = ("wave", "raise", "guide")


def reference(problem, wrist, elbow, options: RetargetOptions):
    """Per-frame bounded least squares, multi-start on frame 0, warm-started after."""
    e_pts = problem.elbow_points(elbow)
    w = options.elbow_weight
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    out = np.empty((len(wrist), len(lo)))
    q = None
    for t in range(len(wrist)):
        fun = lambda x: problem.residual(x, wrist[t], e_pts[t], w)  # noqa: E731
        jac = lambda x: -problem.residual_and_jacobian(x, wrist[t], e_pts[t], w)[1]  # noqa: E731
        starts = ([np.asarray(problem.standing)] + list(_starts(problem, 8, 1))) if q is None else [q]
        best = None
        for x0 in starts:
            res = least_squares(fun, np.clip(x0, lo, hi), jac=jac, bounds=(lo, hi), xtol=1e-10, ftol=1e-10)
            if best is None or res.cost < best.cost:
                best = res
        q = best.x
        out[t] = q
    return out


def stats(werr, eerr):
    w = np.concatenate(werr)
    e = np.concatenate(eerr)
    return w.mean(), np.percentile(w, 95), e.mean()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="skip the reference solver")
    ap.add_argument("--robots", default="g1,talos")
    args = ap.parse_args()
    clips = sorted(DEMOS.rglob("*.bvh"))
    if not clips:
        print(f"no BVH clips under {DEMOS}", file=sys.stderr)
        return 1
    options = RetargetOptions()
    ratios = []
    head = (f"{'clip':38s} {'robot':6s} {'frames':>6s} {'xRT':>6s} {'wrist':>6s} {'p95':>6s} {'elbow':>6s} "
            f"{'over':>5s} {'maxstep':>8s} {'ok':>3s} | {'ref wr':>6s} {'ref95':>6s} {'ref el':>6s} {'r.mean':>6s} {'r.p95':>6s}"
            f" | {'free':>6s} {'free95':>6s}")
    print(head)
    print("-" * len(head))
    t_start = time.perf_counter()
    for robot_name in args.robots.split(","):
        robot = load_robot(robot_name)
        for clip in clips:
            demo = read_demo(clip)
            targets = normalize(demo)
            solve(targets, robot, options=options)                      # warm-up
            best = np.inf
            for _ in range(3 if demo.n_frames < 600 else 1):
                t0 = time.perf_counter()
                path = solve(targets, robot, options=options)
                best = min(best, time.perf_counter() - t0)
            xrt = demo.duration / best
            over = float(max(np.max(path.q - robot.upper), np.max(robot.lower - path.q), 0.0))
            steps = np.abs(np.diff(path.q, axis=0))
            allowed = np.outer(np.diff(path.times), robot.velocity * options.velocity_scale)
            ok = bool(np.all(steps <= allowed + 1e-9))
            sides = sorted(path.wrist_error)
            wm, w95, em = stats([path.wrist_error[s] for s in sides], [path.elbow_error[s] for s in sides])
            line = (f"{clip.parent.name + '/' + clip.stem[:30]:38s} {robot_name:6s} {demo.n_frames:6d} {xrt:6.0f} "
                    f"{wm:6.3f} {w95:6.3f} {em:6.1f} {over:5.0g} {steps.max():8.3f} {'yes' if ok else 'NO':>3s}")
            if not args.quick and clip.parent.name.startswith("bandai") and any(k in clip.stem for k in REFERENCE_CLIPS):
                werr, eerr = [], []
                for s in sides:
                    problem = arm_problem(robot, s)
                    wrist, elbow = problem.targets(targets)
                    qr = reference(problem, wrist, elbow, options)
                    a, b = _arm_errors(problem, qr, wrist, elbow)
                    werr.append(a)
                    eerr.append(b)
                rm, r95, re_ = stats(werr, eerr)
                line += f" | {rm:6.3f} {r95:6.3f} {re_:6.1f} {wm / rm:6.2f} {w95 / r95:6.2f}"
                # ours with the velocity bound lifted: how much of the gap the bound explains
                free = solve(targets, dataclasses.replace(robot, velocity=robot.velocity * 1e3), options=options)
                fm, f95, _ = stats([free.wrist_error[s] for s in sides], [free.elbow_error[s] for s in sides])
                line += f" | {fm:6.3f} {f95:6.3f}"
                ratios.append((clip.stem, robot_name, wm / rm, w95 / r95, em, re_, fm / rm, f95 / r95))
            print(line, flush=True)
    if ratios:
        print()
        print("targets: mean wrist <= 1.25x reference, p95 <= 1.5x, mean elbow <= 10 deg")
        print("  (free: the same solver without the velocity bound; the reference has none either)")
        for stem, rob, rm, r95, em, rem, fm, f95 in ratios:
            flags = [n for n, bad in (("mean", rm > 1.25), ("p95", r95 > 1.5), ("elbow", em > 10)) if bad]
            print(f"  {stem[:40]:40s} {rob:6s} mean x{rm:5.2f}  p95 x{r95:5.2f}  elbow {em:5.1f} deg "
                  f"(ref {rem:4.1f})  free x{fm:5.2f} x{f95:5.2f}  {'MISS: ' + ', '.join(flags) if flags else 'ok'}")
    print(f"\ntotal bench time {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
