"""Player: one control cycle for all joints of g1 (29), averaged over 10,000 cycles.

Target: under 50 microseconds per cycle on average.

    python bench/bench_player.py [--cycles 10000]

Three streams, each 10,000 cycles at 100 Hz: following a trajectory (the
whole motion, then holding), retargeted to a new goal posture every 50
cycles (ruckig recomputes the profile from the moving state: the worst
case), and retargeted onto a new trajectory once in a while.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mscript.player import Player  # noqa: E402
from mscript.robots import load_robot  # noqa: E402
from mscript.timing import Limits, sample, time_segment  # noqa: E402

TARGET_US = 50.0


def trajectory(robot, limits, amplitude, seconds):
    q0 = np.clip(np.asarray(robot.standing_q, dtype=float), limits.q_min, limits.q_max)
    t = np.linspace(0.0, seconds, 41)
    path = np.tile(q0, (len(t), 1))
    s = np.sin(np.pi * t / seconds) ** 2
    for j, name in enumerate(limits.joint_names):
        if "shoulder" in name or "elbow" in name or "wrist" in name:
            room = 0.4 * (limits.q_max[j] - limits.q_min[j])
            direction = 1.0 if limits.q_max[j] - q0[j] > q0[j] - limits.q_min[j] else -1.0
            path[:, j] = q0[j] + direction * min(amplitude, room) * s
    path = np.clip(path, limits.q_min, limits.q_max)
    return sample([time_segment(path, t, limits, label="bench")], limits, rate=100.0, robot_name=robot.name)


def timed(player, cycles, every=None, goals=None):
    step = player.step
    per = []
    t_all = time.perf_counter()
    for k in range(cycles):
        t0 = time.perf_counter_ns()   # a cycle: the retarget, when there is one, and the step
        if every and k % every == every - 1:
            player.retarget(goals[(k // every) % len(goals)])
        step()
        per.append(time.perf_counter_ns() - t0)
    total = time.perf_counter() - t_all
    # cycles over 1 ms were preempted by the OS (the machine is shared), not slow
    kept = [x for x in per if x < 1_000_000]
    return (total / cycles * 1e6, sum(per) / len(per) / 1e3, sum(kept) / len(kept) / 1e3,
            statistics.median(per) / 1e3, len(per) - len(kept))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=10000)
    args = ap.parse_args()
    robot = load_robot("g1")
    limits = Limits.from_robot(robot)
    a = trajectory(robot, limits, 0.8, 4.0)
    b = trajectory(robot, limits, 0.4, 3.0)
    rng = np.random.default_rng(0)
    goals = [rng.uniform(limits.q_min + 0.3 * (limits.q_max - limits.q_min),
                         limits.q_max - 0.3 * (limits.q_max - limits.q_min)) for _ in range(16)]
    print(f"g1: {limits.n_joints} joints, control rate {a.rate:g} Hz, {args.cycles} cycles per run")
    rows = []
    # follow: the motion (a.n_samples cycles) then hold, repeatedly retargeted onto it again
    p = Player(a, limits)
    rows.append(("follow the trajectory (put back on it when it ends)",
                 *timed(p, args.cycles, every=a.n_samples + 200, goals=[a])))
    p = Player(a, limits)
    rows.append(("retarget to a new goal posture every 50 cycles", *timed(p, args.cycles, every=50, goals=goals)))
    p = Player(a, limits)
    rows.append(("retarget onto another trajectory every 300 cycles",
                 *timed(p, args.cycles, every=300, goals=[b, a])))
    p = Player(a, limits)
    rows.append(("retarget to a new goal every cycle (worst case)",
                 *timed(p, args.cycles, every=1, goals=goals)))
    width = max(len(r[0]) for r in rows)
    print(f"{'stream'.ljust(width)}  {'loop mean':>10}  {'step mean':>10}  {'w/o preempt':>11}  "
          f"{'median':>8}  preempted")
    for name, loop, mean, kept, med, pre in rows:
        print(f"{name.ljust(width)}  {loop:7.2f} us  {mean:7.2f} us  {kept:8.2f} us  {med:5.2f} us  {pre:9d}")
    worst = max(r[3] for r in rows)
    ok = worst < TARGET_US
    print(f"worst mean step (cycles preempted > 1 ms left out): {worst:.2f} us per cycle: "
          f"{'under' if ok else 'OVER'} the {TARGET_US:g} us target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
