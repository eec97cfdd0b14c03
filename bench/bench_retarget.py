"""Retargeting benchmark: speed and fidelity on every BVH clip, g1 and talos.

    python bench/bench_retarget.py [--quick] [--robots g1,talos] [--clips SUBSTRING]

Per clip and robot: frames, x real time (clip duration / wall time of
``retarget.solve``, one core, no cache, warm, best of 3 runs), mean and 95th percentile wrist
error (fraction of the robot's arm length), mean elbow direction error
(degrees), worst joint-limit overshoot (must be 0), largest joint step
between frames (rad), the largest step as a fraction of its joint's velocity
limit x frame time ("/vdt", at most 1) and whether every step is within it.

On the Bandai wave, raise and guide clips a reference runs side by side:
per-frame ``scipy.optimize.least_squares`` with the joint limits as bounds,
the same wrist + elbow targets and residual, several starts on the first
frame, warm-started after (no velocity bound). Its joint limits are the ones
the robot model exposes to mscript (``arm_problem(robot, side).lower/upper``,
i.e. the URDF limits intersected with the profile's ``[position]``
narrowings: those are the robot's limits in mscript); it has no keep-out, so
on robots with ``[keepout]`` (g1) it may put a hand into the hip where ours
may not. Column "ref+ko" is the same reference with the keep-out rows
(``ArmProblem.augmented``: one-sided, the same volumes as ours, including
their motion with head and torso) added to its residual: the like-for-like
comparison on such robots. Ratios are printed against the targets: mean
wrist <= 1.25x reference, p95 <= 1.5x, elbow <= 10 deg (against both
references where the robot has a keep-out).
Column "ref+all": the same reference held to all of ours' hard constraints: each
frame after the first also within the step bound of the previous frame's solution
(velocity x velocity_scale x dt, intersected with the limits) and, where the robot has
one, the keep-out rows. It is greedy (a per-frame solver cannot plan ahead), so it is a
like-for-like reference, not the best step-bounded path. "ref /vdt" is the bare
reference's own largest step over that bound (ours is always <= 1).
Columns "free": our solver with the velocity bound lifted (the reference has
none), to show how much of any gap the robot's velocity limit explains: where
"free" meets the targets and the bounded solver does not, the gap is the
price of the velocity limit (the bounded path is the best step-bounded one,
to within its linearization: see docs/retargeting.md).

Last measured (2026-12-13, retarget-5, a 2-core machine shared with other jobs, so
the x real time column is low and noisy; CPU time of the G1 dance solve 1.9-2.0 s
against 1.48 s for retarget-3 back to back, i.e. ~32x real time, not the 300x the
issue asks for): G1 meets every target against "ref+ko" (mean x0.99-1.07,
p95 x1.00-1.22); against the bare reference it misses the mean on raise-up-both
(x1.29), raise-up-right (x1.77), wave-left (x1.76, p95 x2.52) and wave-right (x1.48),
which "ref+ko" shows to be the keep-out's price. Talos misses on all seven clips
(mean x1.11-4.25; its reference's own elbow error is 10-14 deg on five). Details and
the before/after figures: docs/retargeting.md, "Measured".

retarget-6 (2026-12-13, same machine, same load): the same outputs to solver tolerance,
less overhead: CPU time of the G1 dance solve 1.38 s against 1.67-1.76 s for retarget-5
(interleaved; ~46x real time); this script's xRT column (wall time) is too noisy on the
shared machine to show it (docs/retargeting.md, "Speed, retarget-6").

retarget-7 (2026-12-13): the refine (docs/retargeting.md, "Fidelity, retarget-7"). "free"
now matches the reference on every Talos clip (x1.00-1.02; before x1.11-2.25): what is left
of each Talos miss is the URDF's arm velocity limits. Talos meets mean and p95 on
guide_proud and wave-both (elbow: the reference's own 10.4 / 13.9 deg), G1 on raise-up-both
too (x1.25); G1 still within all targets against "ref+ko". Speed: G1 dance ~1.25-1.3 s CPU
as before, Talos +12-18% (0.44-0.47 s).
The same run with "ref+all" (load ~2): the bare reference breaks the step bound on 12 of
the 14 clip-robot pairs (its largest step 1.06-1.93x velocity x dt; within it only on
guide and guide_proud of G1 and guide_proud of Talos), and against "ref+all" ours meets
mean and p95 on all 14 (mean x0.68-1.02, p95 x0.54-1.08). The elbow misses on Talos (guide
10.5, raise-up-both 10.2, wave-both 13.9 deg) are the reference's own (10.5, 9.9, 13.9):
the profile's narrowed lift limit (0.17 rad, keeps the hands off the thighs).

The speed pass after retarget-7 (2026-12-13, docs/retargeting.md "Speed, after retarget-7"):
the same algorithm with less work per QP iteration, fewer iterations and cheaper
linearizations; every figure of this script's tables the same as before (one /vdt 0.998 ->
0.999). CPU time of the G1 dance solve (OMP_NUM_THREADS=1, min of 5, interleaved) ~1.25 s
-> ~0.96-0.98 s (~65x real time); 300x is not met. Without OMP_NUM_THREADS=1 (the command
line's default) it had cost 2.4-4.5 s of CPU time (OpenBLAS threads spinning around the QP's
long dot products), now the same as with it.

retarget-9 (2026-12-13, docs/retargeting.md "Speed, retarget-8 and retarget-9"): a leaner QP loop (~5% of QP
time). Round changes that made the G1 dance 14-20% faster still (0.76-0.86 s CPU) were taken out:
they moved the dance's key frames and the stochastic model's TV (issue 6). 300x not met.

retarget-10 (2026-12-13, docs/retargeting.md "Speed, retarget-10"): the same algorithm with its
hot loops compiled by numba (mscript/retarget/_jit.py). Every figure of the --quick table is the
same as retarget-9's as printed (42 clip-robot pairs); joint paths within 3e-11 rad on the Bandai
guide/raise/wave clips, 2.2e-5 rad on the G1 dance (rounding amplified by the solver's discrete
decisions). CPU time of the dance solve (OMP_NUM_THREADS=1, median of 5, interleaved with
retarget-9): G1 0.98-1.03 -> 0.43-0.45 s (~145x real time; 300x not met), Talos 0.42 -> 0.19 s
(~330x). The xRT column of short clips rises 2-7x. The first solve after an install compiles
the kernels (~17 s, once: numba's cache).

retarget-11 (2026-12-13, docs/retargeting.md "Speed, retarget-11"): the same algorithm, the QP's
band factorization written out for bandwidth 8 and the rounds' numpy glue compiled. Every figure
of the --quick table the same as retarget-10's as printed (42 clip-robot pairs). CPU time of the
dance solve (OMP_NUM_THREADS=1, median of 5, three processes interleaved with retarget-10): G1
0.438-0.442 -> 0.294-0.312 s (~210x real time; 300x not met), Talos 0.19-0.20 -> 0.15 s (~415x).

retarget-12 (2026-12-13, docs/retargeting.md "Speed, retarget-12"): the same algorithm, the
interior point's per-iteration passes rearranged (~0.52 -> ~0.37 ms an iteration on the G1
dance). Every figure of the --quick table the same as retarget-11's as printed (42 clip-robot
pairs). CPU time of the dance solve (OMP_NUM_THREADS=1, median of 5, three processes
interleaved with retarget-11): G1 0.293-0.299 -> 0.265-0.268 s (~237x real time; 300x not met),
Talos 0.149-0.154 -> 0.130-0.134 s (~480x).

retarget-13 (2026-12-13, docs/retargeting.md "Speed, retarget-13"): each independent window
its own interior point, the rounds' QP assembled in compiled code, the kinematics inlined.
The fidelity table the same as retarget-12's as printed but one /vdt digit (wave both hands,
g1: 0.999 -> 0.998). CPU time of the dance solve (best of 7 per process, seven processes
interleaved with retarget-12): G1 0.272-0.291 -> 0.193-0.206 s (~320x real time), Talos
0.10 s. The x real time column is now the best of 3 timed runs on every clip (long clips
had one: a single run on this shared 2-core machine varies by +-5%).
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
from mscript.retarget.ik import _arm_errors, _starts, arm_problem, keepout_volumes  # noqa: E402
from mscript.robots import load_robot  # noqa: E402

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos"
REFERENCE_CLIPS = ("wave", "raise", "guide")


def reference(problem, wrist, elbow, options: RetargetOptions, volumes=None, keepout: bool = False,
              times=None):
    """Per-frame bounded least squares, multi-start on frame 0, warm-started after.

    ``keepout``: the residual also has the one-sided keep-out rows (``volumes``: per-frame
    end points from ``keepout_volumes``, or None for the standing ones).
    ``times``: ``(n,)`` s; given, each frame after the first is also held within the step bound
    of the previous frame's solution (``velocity x velocity_scale x dt`` per joint, intersected
    with the limits): the same per-frame solver under ours' hard velocity constraint, greedy
    (it cannot plan ahead, so it is not the best step-bounded path, only a like-for-like one)."""
    e_pts = problem.elbow_points(elbow)
    w = options.elbow_weight
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    out = np.empty((len(wrist), len(lo)))
    q = None
    for t in range(len(wrist)):
        if keepout:
            va, vb = (None, None) if volumes is None else (volumes[0][t], volumes[1][t])
            fun = lambda x: problem.augmented(x, wrist[t], e_pts[t], w, va, vb)[0]  # noqa: E731
            jac = lambda x: -problem.augmented(x, wrist[t], e_pts[t], w, va, vb)[1]  # noqa: E731
        else:
            fun = lambda x: problem.residual(x, wrist[t], e_pts[t], w)  # noqa: E731
            jac = lambda x: -problem.residual_and_jacobian(x, wrist[t], e_pts[t], w)[1]  # noqa: E731
        starts = ([np.asarray(problem.standing)] + list(_starts(problem, 8, 1))) if q is None else [q]
        lo_t, hi_t = lo, hi
        if times is not None and q is not None:
            b = problem.velocity * options.velocity_scale * (times[t] - times[t - 1])
            lo_t, hi_t = np.maximum(lo, q - b), np.minimum(hi, q + b)
            hi_t = np.maximum(hi_t, lo_t + 1e-12)             # least_squares needs lo < hi
        best = None
        for x0 in starts:
            res = least_squares(fun, np.clip(x0, lo_t, hi_t), jac=jac, bounds=(lo_t, hi_t), xtol=1e-10,
                                ftol=1e-10)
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
    ap.add_argument("--clips", default="", help="only clips whose name contains this")
    args = ap.parse_args()
    clips = sorted(c for c in DEMOS.rglob("*.bvh") if args.clips in c.name)
    if not clips:
        print(f"no BVH clips under {DEMOS}", file=sys.stderr)
        return 1
    options = RetargetOptions()
    ratios = []
    head = (f"{'clip':38s} {'robot':6s} {'frames':>6s} {'xRT':>6s} {'wrist':>6s} {'p95':>6s} {'elbow':>6s} "
            f"{'over':>5s} {'maxstep':>8s} {'/vdt':>5s} {'ok':>3s} | {'ref wr':>6s} {'ref95':>6s} {'ref el':>6s} {'r.mean':>6s} {'r.p95':>6s}"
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
            for _ in range(3):
                t0 = time.perf_counter()
                path = solve(targets, robot, options=options)
                best = min(best, time.perf_counter() - t0)
            xrt = demo.duration / best
            over = float(max(np.max(path.q - robot.upper), np.max(robot.lower - path.q), 0.0))
            steps = np.abs(np.diff(path.q, axis=0))
            allowed = np.outer(np.diff(path.times), robot.velocity * options.velocity_scale)
            ok = bool(np.all(steps <= allowed + 1e-9))
            # largest step / (v dt) (a joint without a velocity limit, never driven, counts 0)
            ratio = float(np.max(np.divide(steps, allowed, out=np.zeros_like(steps), where=allowed > 0),
                                 initial=0.0))
            sides = sorted(path.wrist_error)
            wm, w95, em = stats([path.wrist_error[s] for s in sides], [path.elbow_error[s] for s in sides])
            line = (f"{clip.parent.name + '/' + clip.stem[:30]:38s} {robot_name:6s} {demo.n_frames:6d} {xrt:6.0f} "
                    f"{wm:6.3f} {w95:6.3f} {em:6.1f} {over:5.0g} {steps.max():8.3f} {ratio:5.3f} {'yes' if ok else 'NO':>3s}")
            if not args.quick and clip.parent.name.startswith("bandai") and any(k in clip.stem for k in REFERENCE_CLIPS):
                werr, eerr, kwerr, keerr, awerr = [], [], [], [], []
                ref_ratio = 0.0
                volumes = keepout_volumes(robot, path.q) if robot.keepout is not None else None
                for s in sides:
                    problem = arm_problem(robot, s)
                    wrist, elbow = problem.targets(targets)
                    qr = reference(problem, wrist, elbow, options)
                    a, b = _arm_errors(problem, qr, wrist, elbow)
                    werr.append(a)
                    eerr.append(b)
                    bound = np.outer(np.diff(targets.times), problem.velocity * options.velocity_scale)
                    ref_ratio = max(ref_ratio, float(np.max(np.abs(np.diff(qr, axis=0)) / bound, initial=0.0)))
                    # the same reference under all of ours' hard constraints (the step bound, keep-out)
                    qa = reference(problem, wrist, elbow, options, volumes, keepout=robot.keepout is not None,
                                   times=np.asarray(targets.times))
                    awerr.append(_arm_errors(problem, qa, wrist, elbow)[0])
                    if robot.keepout is not None:
                        qk = reference(problem, wrist, elbow, options, volumes, keepout=True)
                        a, b = _arm_errors(problem, qk, wrist, elbow)
                        kwerr.append(a)
                        keerr.append(b)
                rm, r95, re_ = stats(werr, eerr)
                line += f" | {rm:6.3f} {r95:6.3f} {re_:6.1f} {wm / rm:6.2f} {w95 / r95:6.2f}"
                km = k95 = None
                if kwerr:
                    km, k95, _ = stats(kwerr, keerr)
                # ours with the velocity bound lifted: how much of the gap the bound explains
                free = solve(targets, dataclasses.replace(robot, velocity=robot.velocity * 1e3), options=options)
                fm, f95, _ = stats([free.wrist_error[s] for s in sides], [free.elbow_error[s] for s in sides])
                line += f" | {fm:6.3f} {f95:6.3f}"
                if km is not None:
                    line += f" | ref+ko {km:6.3f} {k95:6.3f} x{wm / km:5.2f} x{w95 / k95:5.2f}"
                aw = np.concatenate(awerr)
                am, a95 = aw.mean(), np.percentile(aw, 95)
                line += f" | ref steps /vdt {ref_ratio:5.2f} | ref+all {am:6.3f} {a95:6.3f} x{wm / am:5.2f} x{w95 / a95:5.2f}"
                ratios.append((clip.stem, robot_name, wm / rm, w95 / r95, em, re_, fm / rm, f95 / r95,
                               None if km is None else (wm / km, w95 / k95), ref_ratio, (wm / am, w95 / a95)))
            print(line, flush=True)
    if ratios:
        print()
        print("targets: mean wrist <= 1.25x reference, p95 <= 1.5x, mean elbow <= 10 deg")
        print("  (free: the same solver without the velocity bound; the reference has none either)")
        print("  (ko: against the reference with the same keep-out, on robots that have one)")
        print("  (ref /vdt: the reference's largest step over velocity x frame time, ours is <= 1)")
        print("  (all: against the reference held to all of ours' hard constraints, step bound and keep-out)")
        for stem, rob, rm, r95, em, rem, fm, f95, ko, rstep, al in ratios:
            flags = [n for n, bad in (("mean", rm > 1.25), ("p95", r95 > 1.5), ("elbow", em > 10)) if bad]
            extra = ""
            if ko is not None:
                kflags = [n for n, bad in (("mean", ko[0] > 1.25), ("p95", ko[1] > 1.5)) if bad]
                extra = f"  ko x{ko[0]:5.2f} x{ko[1]:5.2f} {'MISS: ' + ', '.join(kflags) if kflags else 'ok'}"
            aflags = [n for n, bad in (("mean", al[0] > 1.25), ("p95", al[1] > 1.5)) if bad]
            extra += (f"  ref /vdt {rstep:5.2f}  all x{al[0]:5.2f} x{al[1]:5.2f} "
                      f"{'MISS: ' + ', '.join(aflags) if aflags else 'ok'}")
            print(f"  {stem[:40]:40s} {rob:6s} mean x{rm:5.2f}  p95 x{r95:5.2f}  elbow {em:5.1f} deg "
                  f"(ref {rem:4.1f})  free x{fm:5.2f} x{f95:5.2f}  {'MISS: ' + ', '.join(flags) if flags else 'ok'}"
                  f"{extra}")
    print(f"\ntotal bench time {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
