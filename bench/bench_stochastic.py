"""Stochastic model benchmark (issue 6): the Bandai punch and dance clips on g1.

    python bench/bench_stochastic.py [--vigilance V] [--gamma G] [--seeds-safety N] [--sweep]

Per clip (retargeted to g1, cached; key frames from ``mscript.keyframes``):

- clusters (Gaussian ART, per-joint geometric-mean match, features in
  spreads), key frames -> visits (consecutive repeats merged), the share of
  self-transitions among consecutive *key frames* (what merging removes);
- TV (target < 0.15, seeds 0-19 x 60 s; successors dealt from per-row decks,
  see ``mscript.models.stochastic``), two definitions, both reported:
  *per motion*: for one generated motion, its transition frequencies between
  visits against the learned walk (:attr:`StochasticModel.walk`: the graph
  plus the source-end jumps), row by row ``1/2 sum_j |f(j|i) - P(j|i)|``
  weighted by how often the motion left ``i``; the mean over the 20 seeds.
  *pooled*: the same on the 20 motions' transition counts added together
  (the frequencies averaged over the seeds);
- whether every generated key posture lies within the demonstrated range of
  every joint (and the joint limits);
- verbatim: the longest run of consecutive visits of a generated motion
  whose merged cluster sequence occurs in the source's merged cluster
  sequence (longest common substring), max and mean over the seeds, target <= 5;
- time (dance), one core, median of 5: key frames of the source (first
  extraction, and from the key-frame cache ``mscript.compose._source_keyframes``:
  in-process memo / disk), learning, the clearance set-up
  (:meth:`mscript.models.safety.Clearance.for_model`), generating 60 s with
  and without the clearance checks (of it, the spline check after the walk), and timing: a stochastic piece is key
  frames already (``Piece.keyframes``), so ``mscript.timing.time_segment`` on
  them plus ``mscript.timing.sample`` at 100 Hz (``time_pieces`` adds only the
  move from standing); the 300 ms budget is learn + clearance set-up + generate + timing;
- safety: ``--seeds-safety`` (default 100) seeds per clip, each generated
  with the clearance checks (self-collision and balance, with margins), timed and validated
  (``mscript.validate.validate``: limits, self-collision, balance), counting
  limit violations and self-collisions (and, apart, balance) and the seeds
  with any.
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

from mscript.compose import BuildContext, Piece, _PathView, _source_keyframes  # noqa: E402
from mscript.compose.timed import time_pieces  # noqa: E402
from mscript.demos import read_demo  # noqa: E402
from mscript.errors import MscriptError  # noqa: E402
from mscript.keyframes.motion import DEMONSTRATED_POSTURES, extract_keyframes  # noqa: E402
from mscript.models import DEFAULT_GAMMA, DEFAULT_VIGILANCE, generate_motion, learn, verbatim_run  # noqa: E402
from mscript.models.safety import Clearance  # noqa: E402
from mscript.timing import Limits, sample, time_segment  # noqa: E402
from mscript.retarget import Cache, retarget  # noqa: E402
from mscript.robots import load_robot  # noqa: E402
from mscript.validate import validate  # noqa: E402

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos" / "bandai1"
CLIPS = {"punch": "dataset-1_punch_normal_001.bvh", "dance": "dataset-1_dance-short_normal_001.bvh"}
#: Vigilance per clip, as a script would set it (``vigilance`` in the ``stochastic`` block). The
#: 7.4 s punch has ~42 key frames: at the default 0.75 they fall into 3 postures (26, 15 and 1 key
#: frames), a graph on which no walk keeps the verbatim limit and the learned frequencies both
#: (TV 0.26, see ``--sweep``); 0.9 gives 5 postures. The 63 s dance keeps the default.
VIGILANCE = {"punch": 0.9, "dance": DEFAULT_VIGILANCE}


def _vigilance(text: str | None) -> dict[str, float]:
    """``--vigilance``: one number for both clips, or ``punch=0.9,dance=0.75``."""
    out = dict(VIGILANCE)
    if text:
        for part in text.split(","):
            name, _, value = part.rpartition("=")
            for clip in ([name] if name else list(out)):
                if clip not in out:
                    raise SystemExit(f"--vigilance: unknown clip '{clip}' (expected one of: {', '.join(out)})")
                out[clip] = float(value)
    return out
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
    clearance = Clearance.for_model(robot, model)
    tvs, runs, inside, n_keys, n_visits = [], [], True, [], []
    pooled = np.zeros((model.k, model.k))
    q = np.asarray(keys.q)
    lo, hi = np.maximum(q.min(axis=0), robot.lower), np.minimum(q.max(axis=0), robot.upper)
    for seed in SEEDS:
        g = generate_motion(model, DURATION, seed, clearance=clearance, initial=robot.standing_q)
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
        print(f"  60 s motions (with the clearance checks), seeds 0-19: {res['visits']:.0f} visits, {res['keys']:.0f} key frames each on average")
        print(f"  TV distance to the learned graph: mean per motion {res['tv']:.3f}, "
              f"20 motions pooled {res['tv_pooled']:.3f} (target < 0.15)")
        print(f"  all key postures within the demonstrated range of every joint (and the limits): {inside}")
        print(f"  longest verbatim run of the source's merged cluster sequence: max {res['run_max']}, "
              f"mean {res['run_mean']:.1f} visits (target <= 5)")
    return res


def piece_of(g, driven) -> Piece:
    return Piece(np.asarray(g.times, float), np.array(g.postures, float), driven, "stochastic", keyframes=True)


def timing(path, robot, vigilance: float, gamma: float, cache) -> dict:
    """Median seconds of each stage on the dance, one core."""
    out: dict[str, list[float]] = {k: [] for k in ("keyframes", "keyframes_cached", "learn", "clearance",
                                                   "generate_free", "generate", "time_segment", "sample",
                                                   "path_check")}
    view = _PathView(robot.name, np.asarray(path.times) - path.times[0], np.asarray(path.q),
                     tuple(robot.joint_names), ())
    ctx = BuildContext(robot=robot, cache=cache)
    limits = Limits.from_robot(robot)
    for seed in range(5):
        t0 = time.perf_counter()
        extract_keyframes(path, DEMONSTRATED_POSTURES, position_limits=(robot.lower, robot.upper))
        t1 = time.perf_counter()
        keys = _source_keyframes(view, "dance", ctx)
        t2 = time.perf_counter()
        m = learn([keys], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
        t3 = time.perf_counter()
        clearance = Clearance.for_model(robot, m)
        spent = [0.0]
        check = clearance.path_clear

        def path_clear(*args, **kwargs):  # the spline check after the walk, timed apart
            s0 = time.perf_counter()
            try:
                return check(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - s0

        clearance.path_clear = path_clear
        t4 = time.perf_counter()
        generate_motion(m, DURATION, seed)
        t5 = time.perf_counter()
        g = generate_motion(m, DURATION, seed, clearance=clearance, initial=robot.standing_q)
        t6 = time.perf_counter()
        try:
            seg = time_segment(np.array(g.postures), np.array(g.times), limits, label="stochastic")
            t7 = time.perf_counter()
            sample([seg], limits, rate=100.0, robot_name=robot.name)
        except MscriptError as exc:
            print(f"  (timing seed {seed} failed: {exc})")
            t7 = time.perf_counter()
        t8 = time.perf_counter()
        for key, dt in zip(out, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6, t8 - t7, spent[0])):
            out[key].append(dt)
    return {k: statistics.median(v) for k, v in out.items()}


def safety(keys, robot, vigilance: float, gamma: float, n: int) -> tuple[Counter, int, int, float, Counter]:
    """Over ``n`` seeds (generate with the clearance checks, time, validate): violations by kind, seeds
    with a limit violation or self-collision, seeds with a balance violation, seconds per seed, and the
    generation's clearance statistics summed."""
    model = learn([keys], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
    clearance = Clearance.for_model(robot, model)
    driven = model.active
    kinds: Counter = Counter()
    stats: Counter = Counter()
    bad = unbalanced = 0
    t0 = time.perf_counter()
    for seed in range(n):
        g = generate_motion(model, DURATION, seed, clearance=clearance, initial=robot.standing_q)
        stats.update(dict(g.stats))
        try:
            traj, _ = time_pieces([piece_of(g, driven)], robot)
        except MscriptError as exc:
            kinds["timing failed: " + str(exc).split(":")[0][:40]] += 1
            bad += 1
            continue
        report = validate(traj, robot)
        for v in report.violations:
            kinds[v.kind] += 1
        bad += any(v.kind != "balance" for v in report.violations)
        unbalanced += any(v.kind == "balance" for v in report.violations)
    return kinds, bad, unbalanced, (time.perf_counter() - t0) / max(n, 1), stats


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vigilance", default=None,
                    help="one number for both clips, or per clip: punch=0.9,dance=0.75 (default: VIGILANCE)")
    ap.add_argument("--gamma", type=float, default=DEFAULT_GAMMA)
    ap.add_argument("--seeds-safety", type=int, default=100, help="seeds per clip for validation (0: skip)")
    ap.add_argument("--sweep", action="store_true", help="also print a vigilance x gamma table for both clips")
    args = ap.parse_args()
    vigilance = _vigilance(args.vigilance)

    robot = load_robot("g1")
    cache = Cache.default()
    print(f"g1, Gaussian ART vigilance {', '.join(f'{k} {v:g}' for k, v in vigilance.items())} "
          f"(per-joint geometric mean), gamma {args.gamma:g} "
          f"spreads; {len(SEEDS)} seeds x {DURATION:.0f} s")
    data = {}
    for name, file in CLIPS.items():
        path = retarget(read_demo(DEMOS / file), robot, cache=cache)
        keys = extract_keyframes(path, DEMONSTRATED_POSTURES, position_limits=(robot.lower, robot.upper))
        data[name] = (keys, path)
        print(f"\n{name} ({file}, {path.duration:.1f} s, {path.n_frames} frames)")
        evaluate(name, keys, robot, vigilance[name], args.gamma)

    t = timing(data["dance"][1], robot, vigilance["dance"], args.gamma, cache)
    budget = t["learn"] + t["clearance"] + t["generate"] + t["time_segment"] + t["sample"]
    print(f"\ndance, 60 s, one core, median of 5 (ms):")
    print(f"  key frames of the 63 s source: first extraction {t['keyframes'] * 1e3:.0f}, "
          f"from the key-frame cache {t['keyframes_cached'] * 1e3:.2f}")
    print(f"  learn {t['learn'] * 1e3:.1f} + clearance set-up {t['clearance'] * 1e3:.0f} + generate "
          f"{t['generate'] * 1e3:.0f} (with the clearance checks; {t['generate_free'] * 1e3:.1f} without) "
          f"+ timing: time_segment {t['time_segment'] * 1e3:.0f} + sample {t['sample'] * 1e3:.0f} "
          f"= {budget * 1e3:.0f} ms (budget 300 ms)")
    print(f"  of generate: the spline check after the walk (Clearance.path_clear) {t['path_check'] * 1e3:.0f} ms "
          f"({t['path_check'] / t['generate']:.0%})")

    if args.seeds_safety:
        for name, (keys, path) in data.items():
            kinds, bad, unbalanced, per, stats = safety(keys, robot, vigilance[name], args.gamma, args.seeds_safety)
            limits_n = sum(v for k, v in kinds.items() if k in ("position", "velocity", "acceleration", "jerk"))
            print(f"{name}: {args.seeds_safety} seeds generated (clearance checks), timed and validated: "
                  f"{limits_n} limit violations, {kinds.get('collision', 0)} self-collisions "
                  f"({bad} seeds with either); balance: {kinds.get('balance', 0)} ({unbalanced} seeds); "
                  f"other: {dict((k, v) for k, v in kinds.items() if k.startswith('timing')) or 'none'} "
                  f"({per:.2f} s per seed)")
            print(f"  clearance, summed over the seeds: {dict(stats)}")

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
