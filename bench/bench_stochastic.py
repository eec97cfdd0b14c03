"""Stochastic model benchmark (issue 6): the Bandai punch and dance clips on g1.

    python bench/bench_stochastic.py [--vigilance V] [--gamma G] [--seeds-safety N] [--sweep]

Per clip (retargeted to g1, cached; key frames from ``mscript.keyframes``):

- clusters (Gaussian ART, per-joint geometric-mean match, features in
  spreads), key frames -> visits (consecutive repeats merged), the share of
  self-transitions among consecutive *key frames* (what merging removes);
- TV: per 60 s generated motion, the total-variation distance between its
  transition frequencies between visits and the learned walk
  (:attr:`StochasticModel.walk`: the graph plus the source-end jumps), row by
  row ``1/2 sum_j |f(j|i) - P(j|i)|`` weighted by how often the motion left
  ``i``; mean over seeds 0-19, and the same on the 20 motions' transitions
  pooled (the frequencies averaged over the seeds); target < 0.15;
- whether every generated key posture lies within the demonstrated range of
  every joint (and the joint limits);
- verbatim: the longest run of consecutive visits of a generated motion
  whose merged cluster sequence occurs in the source's merged cluster
  sequence (longest common substring), max and mean over the seeds, target <= 5;
- time (dance): learning from the clip's key frames, generating 60 s and
  timing it (``mscript.compose.timed.time_pieces``: toppra + ruckig + sampling
  at 100 Hz), median of 5, one core; key-frame extraction from the cached
  retargeted path is reported apart;
- safety: ``--seeds-safety`` (default 100) seeds per clip, each generated,
  timed and validated (``mscript.validate.validate``: limits,
  self-collision, balance), counting violations by kind.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mscript.compose import Piece  # noqa: E402
from mscript.compose.timed import time_pieces  # noqa: E402
from mscript.demos import read_demo  # noqa: E402
from mscript.errors import MscriptError  # noqa: E402
from mscript.keyframes.motion import extract_keyframes  # noqa: E402
from mscript.models import DEFAULT_GAMMA, DEFAULT_VIGILANCE, generate_motion, learn, verbatim_run  # noqa: E402
from mscript.retarget import Cache, retarget  # noqa: E402
from mscript.robots import load_robot  # noqa: E402
from mscript.validate import validate  # noqa: E402

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos" / "bandai1"
CLIPS = {"punch": "dataset-1_punch_normal_001.bvh", "dance": "dataset-1_dance-short_normal_001.bvh"}
SEEDS = range(20)
DURATION = 60.0


def transition_counts(ids: np.ndarray, k: int) -> np.ndarray:
    c = np.zeros((k, k))
    np.add.at(c, (ids[:-1], ids[1:]), 1)
    return c


def tv_distance(counts: np.ndarray, walk: np.ndarray) -> float:
    rows = counts.sum(axis=1)
    m = rows > 0
    tv = 0.5 * np.abs(counts[m] / rows[m, None] - walk[m]).sum(axis=1)
    return float((tv * rows[m]).sum() / rows.sum())


def evaluate(name: str, keys, robot, vigilance: float, gamma: float, verbose: bool = True) -> dict:
    model = learn([keys], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
    tvs, runs, inside, n_keys, n_visits = [], [], True, [], []
    pooled = np.zeros((model.k, model.k))
    q = np.asarray(keys.q)
    lo, hi = np.maximum(q.min(axis=0), robot.lower), np.minimum(q.max(axis=0), robot.upper)
    for seed in SEEDS:
        g = generate_motion(model, DURATION, seed)
        c = transition_counts(g.visits, model.k)
        pooled += c
        tvs.append(tv_distance(c, model.walk))
        runs.append(verbatim_run(g.visits, model.sequences))
        inside &= bool(np.all(g.postures >= lo) and np.all(g.postures <= hi))
        n_keys.append(len(g.times))
        n_visits.append(len(g.visits))
    kseq = model.keyframe_sequences[0]
    selfs = float(np.mean(kseq[1:] == kseq[:-1]))
    res = dict(k=model.k, tv=float(np.mean(tvs)), tv_pooled=tv_distance(pooled, model.walk), inside=inside,
               run_max=max(runs), run_mean=float(np.mean(runs)), keys=float(np.mean(n_keys)),
               visits=float(np.mean(n_visits)), selfs=selfs, model=model)
    if verbose:
        print(f"{name}: {len(keys.times)} key frames over {keys.times[-1]:.1f} s -> {model.k} clusters "
              f"(key frames per cluster {sorted(model.populations.tolist(), reverse=True)}); "
              f"{len(model.sequences[0])} visits after merging repeats ({selfs:.0%} of consecutive key frames "
              f"were in the same cluster), {int(model.counts.sum())} transitions, "
              f"dead ends: {model.dead_ends.tolist() or 'none'}")
        print(f"  60 s motions, seeds 0-19: {res['visits']:.0f} visits, {res['keys']:.0f} key frames each on average")
        print(f"  TV distance to the learned graph: mean per motion {res['tv']:.3f}, "
              f"20 motions pooled {res['tv_pooled']:.3f} (target < 0.15)")
        print(f"  all key postures within the demonstrated range of every joint (and the limits): {inside}")
        print(f"  longest verbatim run of the source's merged cluster sequence: max {res['run_max']}, "
              f"mean {res['run_mean']:.1f} visits (target <= 5)")
    return res


def piece_of(g, driven) -> Piece:
    return Piece(np.asarray(g.times, float), np.array(g.postures, float), driven, "stochastic")


def timing(path, robot, vigilance: float, gamma: float) -> dict:
    """Median seconds of each stage on the dance, one core."""
    driven = np.asarray(path.q).max(axis=0) - np.asarray(path.q).min(axis=0) > 1e-9
    out: dict[str, list[float]] = {"keyframes": [], "learn": [], "generate": [], "time": []}
    for seed in range(5):
        t0 = time.perf_counter()
        keys = extract_keyframes(path)
        t1 = time.perf_counter()
        m = learn([keys], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
        t2 = time.perf_counter()
        g = generate_motion(m, DURATION, seed)
        t3 = time.perf_counter()
        try:
            time_pieces([piece_of(g, driven)], robot)
        except MscriptError as exc:
            print(f"  (timing seed {seed} failed: {exc})")
        t4 = time.perf_counter()
        for key, dt in zip(out, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            out[key].append(dt)
    return {k: statistics.median(v) for k, v in out.items()}


def safety(keys, path, robot, vigilance: float, gamma: float, n: int) -> tuple[Counter, int, float]:
    """Violations by kind over ``n`` seeds (generate, time, validate); seeds with any; seconds per seed."""
    model = learn([keys], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
    driven = np.asarray(path.q).max(axis=0) - np.asarray(path.q).min(axis=0) > 1e-9
    kinds: Counter = Counter()
    bad = 0
    t0 = time.perf_counter()
    for seed in range(n):
        g = generate_motion(model, DURATION, seed)
        try:
            traj, _ = time_pieces([piece_of(g, driven)], robot)
        except MscriptError as exc:
            kinds["timing failed: " + str(exc).split(":")[0][:40]] += 1
            bad += 1
            continue
        report = validate(traj, robot)
        for v in report.violations:
            kinds[v.kind] += 1
        bad += bool(report.violations)
    return kinds, bad, (time.perf_counter() - t0) / max(n, 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vigilance", type=float, default=DEFAULT_VIGILANCE)
    ap.add_argument("--gamma", type=float, default=DEFAULT_GAMMA)
    ap.add_argument("--seeds-safety", type=int, default=100, help="seeds per clip for validation (0: skip)")
    ap.add_argument("--sweep", action="store_true", help="also print a vigilance x gamma table for both clips")
    args = ap.parse_args()

    robot = load_robot("g1")
    cache = Cache.default()
    print(f"g1, Gaussian ART vigilance {args.vigilance:g} (per-joint geometric mean), gamma {args.gamma:g} "
          f"spreads; {len(SEEDS)} seeds x {DURATION:.0f} s")
    data = {}
    for name, file in CLIPS.items():
        path = retarget(read_demo(DEMOS / file), robot, cache=cache)
        keys = extract_keyframes(path)
        data[name] = (keys, path)
        print(f"\n{name} ({file}, {path.duration:.1f} s, {path.n_frames} frames)")
        evaluate(name, keys, robot, args.vigilance, args.gamma)

    t = timing(data["dance"][1], robot, args.vigilance, args.gamma)
    total = t["learn"] + t["generate"] + t["time"]
    print(f"\ndance, one core, median of 5: key frames from the cached retargeted path {t['keyframes'] * 1e3:.0f} ms; "
          f"learn {t['learn'] * 1e3:.1f} ms + generate 60 s {t['generate'] * 1e3:.1f} ms + timing "
          f"(time_pieces) {t['time'] * 1e3:.0f} ms = {total * 1e3:.0f} ms (budget 300 ms; with key frames "
          f"{(total + t['keyframes']) * 1e3:.0f} ms)")

    if args.seeds_safety:
        for name, (keys, path) in data.items():
            kinds, bad, per = safety(keys, path, robot, args.vigilance, args.gamma, args.seeds_safety)
            print(f"{name}: {args.seeds_safety} seeds generated, timed and validated: {bad} with violations "
                  f"{dict(kinds) or ''}({per:.2f} s per seed)")

    if args.sweep:
        print("\nsweep: clip, gamma, vigilance -> clusters, TV mean/pooled, verbatim max/mean")
        for name, (keys, _) in data.items():
            for gamma in (2.0, 2.5, 3.0):
                for vig in (0.6, 0.7, 0.75, 0.8, 0.9):
                    r = evaluate(name, keys, robot, vig, gamma, verbose=False)
                    print(f"  {name:5s} gamma {gamma:<4g} vigilance {vig:<5g}: k {r['k']:3d}  TV {r['tv']:.3f}/"
                          f"{r['tv_pooled']:.3f}  verbatim {r['run_max']:2d}/{r['run_mean']:4.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
