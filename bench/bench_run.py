"""Benchmark for ``mscript run`` (issue 4).

    python bench/bench_run.py [--robots g1,talos,romeo,icub] [--quick]

1. Every stdlib script on every robot, through the command line, to CSV;
   then the limits are checked **from the written CSV** by finite
   differences at the output rate: v = Δq/dt, a = Δ²q/dt², j = Δ³q/dt³.
   A k-th difference of samples of a smooth trajectory is a weighted
   average (a B-spline kernel) of its k-th derivative over k sample
   intervals, so it never exceeds the true peak: no allowance is needed for
   the differencing itself. The only allowance is for the CSV's rounding
   (9 significant digits): a rounding error δ in positions can move a k-th
   difference by at most 2^k·δ/dt^k, which is added to each limit.
2. ``mscript run stdlib_motions/welcome.motion`` end to end in a cold
   process with the cache warm (median of 5), target < 2 s; and the timing
   stage alone (``time_pieces``, median of 5, warm) against the motion's
   duration (target ≥ 50x).

Measured (2 cores shared, load average 4-7): every run of the 36 within all
limits from the CSV; two refused by validation for self-collision
(infinity on romeo, known; infinity on g1, from the key postures: the same
with the timing code before the 0.01 s jerk ramps); the timing stage on
welcome 0.15 s of CPU for 23.4 s of motion (158x; by wall time 38-151x
depending on the load); the cold run 1.0 s on a quieter machine, 4.3-5.5 s
under load (CPU 0.95-1.3 s).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SCRIPTS = ["greeting", "handshake", "introduce", "welcome", "heart", "infinity", "mirror_wave",
           "boxing", "dance"]


def csv_limits(path: Path, robot) -> dict[str, float]:
    """Worst ratio to the limit per kind, from a written CSV."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    t, q = data[:, 0], data[:, 1:]
    dt = float(np.median(np.diff(t)))
    delta = np.maximum(np.abs(q).max(axis=0), 1.0) * 5e-9  # half a unit in the 9th digit
    out = {"position": float(np.max(np.maximum((robot.lower - 1e-9 - q) / np.maximum(robot.upper - robot.lower, 1e-9),
                                               (q - robot.upper - 1e-9) / np.maximum(robot.upper - robot.lower, 1e-9)))),
           }
    d = q
    for k, (kind, lim) in enumerate((("velocity", robot.velocity), ("acceleration", robot.acceleration),
                                     ("jerk", robot.jerk)), start=1):
        d = np.diff(d, axis=0) / dt
        allowance = (2 ** k) * delta / dt ** k
        out[kind] = float(np.max(np.abs(d) / (lim + allowance))) if len(d) else 0.0
    return out


def _children_cpu() -> float:
    import os

    t = os.times()
    return t.children_user + t.children_system


def _stages(script: Path) -> None:
    """Where a cold run's time goes: imports and each stage, in a fresh process."""
    code = r"""
import sys, time
t0 = time.perf_counter()
import mscript
from mscript.compose import BuildContext, fill, flatten
from mscript.compose.timed import time_pieces
from mscript.semantics.lower import lower_script
from mscript.validate import validate
t1 = time.perf_counter()
interp = mscript.Interpreter()
checked = interp.check(sys.argv[1]); t2 = time.perf_counter()
robot = interp.robot(None, checked.robot); t3 = time.perf_counter()
pieces = fill(flatten(lower_script(checked), BuildContext(robot=robot, cache=interp.cache())), robot.standing_q)
t4 = time.perf_counter()
traj, _ = time_pieces(pieces, robot); t5 = time.perf_counter()
from mscript.validate.geometry import collision_model
cm = collision_model(robot); t6 = time.perf_counter()
cm.mesh; t7 = time.perf_counter()
report = validate(traj, robot); t8 = time.perf_counter()
print(f"  stages in a cold process: imports {t1 - t0:.2f} s, check {t2 - t1:.2f} s, robot {t3 - t2:.2f} s, "
      f"clips (cache) {t4 - t3:.2f} s, timing incl. key frames {t5 - t4:.2f} s, collision geometry "
      f"{t6 - t5:.2f} s + its meshes {t7 - t6:.2f} s, validate {t8 - t7:.2f} s "
      f"(limits {report.seconds.get('limits', 0):.2f}, collision {report.seconds.get('collision', 0):.2f}, "
      f"balance {report.seconds.get('balance', 0):.2f})")
"""
    r = subprocess.run([sys.executable, "-c", code, str(script)], cwd=REPO, capture_output=True, text=True)
    print(r.stdout.rstrip() if r.returncode == 0 else f"  (stage breakdown failed: {r.stderr.strip()[-200:]})")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", default="g1,talos,romeo,icub")
    ap.add_argument("--quick", action="store_true", help="only welcome on g1 and the speed figures")
    args = ap.parse_args()
    from mscript.robots import load_robot

    robots = args.robots.split(",")
    scripts = ["welcome"] if args.quick else SCRIPTS
    robots = ["g1"] if args.quick else robots
    out_dir = Path(tempfile.mkdtemp(prefix="mscript-bench-run-"))
    print(f"{'script':12s} {'robot':6s} {'rc':>3s} {'dur s':>7s} {'wall s':>7s}  worst ratio from CSV "
          f"(pos<=0, v, a, j <= 1)")
    all_ok = True
    for name in scripts:
        for rname in robots:
            out = out_dir / f"{name}-{rname}.csv"
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "mscript", "run", f"stdlib_motions/{name}.motion",
                                "--robot", rname, "-o", str(out)], cwd=REPO, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if r.returncode != 0:
                errors = [l for l in r.stderr.splitlines() if ": error: " in l or l.startswith("error:")]
                print(f"{name:12s} {rname:6s} {r.returncode:3d}    -    {wall:7.2f}  {len(errors)} errors: "
                      f"{errors[0][:110] if errors else r.stderr.strip()[-110:]}")
                all_ok = False
                continue
            ratios = csv_limits(out, load_robot(rname))
            dur = float(np.loadtxt(out, delimiter=",", skiprows=1, usecols=0)[-1])
            ok = ratios["position"] <= 0 and all(ratios[k] <= 1.0 for k in ("velocity", "acceleration", "jerk"))
            all_ok &= ok
            print(f"{name:12s} {rname:6s} {r.returncode:3d} {dur:7.2f} {wall:7.2f}  "
                  f"pos {ratios['position']:+.3f}  v {ratios['velocity']:.3f}  a {ratios['acceleration']:.3f}  "
                  f"j {ratios['jerk']:.3f}  {'ok' if ok else 'VIOLATION'}")

    # speed: cold process, cache warm (the first run fills the retargeting,
    # collision-geometry and key-frame caches; it is not timed)
    cmd = [sys.executable, "-m", "mscript", "run", "stdlib_motions/welcome.motion", "-o",
           str(out_dir / "w.csv")]
    warm = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    walls, cpus, codes = [], [], set()
    for _ in range(5):
        t0 = time.perf_counter()
        c0 = _children_cpu()
        r = subprocess.run(cmd, cwd=REPO, capture_output=True)
        walls.append(time.perf_counter() - t0)
        cpus.append(_children_cpu() - c0)
        codes.add(r.returncode)
    cold = statistics.median(walls)
    print(f"\nmscript run stdlib_motions/welcome.motion, cold process, cache warm: {cold:.2f} s "
          f"(median of 5; min {min(walls):.2f}, max {max(walls):.2f}; CPU {statistics.median(cpus):.2f} s) "
          f"(target < 2 s) {'PASS' if cold < 2 else 'FAIL'}")
    if codes != {0}:
        errors = [l for l in warm.stderr.splitlines() if ": error: " in l or l.startswith("error:")]
        print(f"  note: the run exits with {sorted(codes)} (validation refused the motion, so nothing was written;"
              f" the time covers every stage but the export): {errors[0][:120] if errors else ''}")
    _stages(REPO / "stdlib_motions" / "welcome.motion")

    # the timing stage alone
    import mscript
    from mscript.compose import BuildContext, fill, flatten
    from mscript.compose.timed import time_pieces
    from mscript.semantics.lower import lower_script

    interp = mscript.Interpreter()
    checked = interp.check(REPO / "stdlib_motions" / "welcome.motion")
    robot = interp.robot(None, checked.robot)
    pieces = fill(flatten(lower_script(checked), BuildContext(robot=robot, cache=interp.cache())),
                  robot.standing_q)
    time_pieces(pieces, robot)  # warm: imports
    stages, stage_cpus = [], []
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        traj, _ = time_pieces(pieces, robot)
        stages.append(time.perf_counter() - t0)
        stage_cpus.append(time.process_time() - c0)
    stage = statistics.median(stages)
    print(f"timing stage on welcome (time_pieces: key frames, timing, transitions): {stage:.3f} s "
          f"(median of 5; CPU {statistics.median(stage_cpus):.3f} s) for {traj.duration:.1f} s of motion = "
          f"{traj.duration / stage:.0f}x faster than the motion (target >= 50x) "
          f"{'PASS' if traj.duration / stage >= 50 else 'FAIL'}")
    print("\nall limits hold on every written sample" if all_ok else "\nSOME RUNS FAILED OR VIOLATED A LIMIT")
    return 0 if all_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
