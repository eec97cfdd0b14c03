"""Stochastic model benchmark (issue 6): the Bandai punch and dance clips on g1.

    python bench/bench_stochastic.py [--vigilance V] [--gamma G] [--keyframes real|every] [--sweep]

Per clip (retargeted to g1, cached; key frames from ``mscript.keyframes``
when it is importable, else every 8th frame as a placeholder, said so):

- clusters, transitions, self-transition share;
- TV: per 60 s generated motion, the total-variation distance between its
  cluster-transition frequencies and the model's transition probabilities
  (row by row, ``1/2 sum_j |f(j|i) - P(j|i)|``, weighted by how often the
  motion left cluster ``i``), against :attr:`StochasticModel.walk` (the
  learned graph, plus the source-end jumps); mean over seeds 0-19, target
  < 0.15; and the same for the 20 motions' transitions pooled;
- whether every generated key posture lies within the demonstrated range of
  every joint (and the joint limits);
- verbatim: the longest run of consecutive generated key frames whose
  cluster sequence appears in the source's cluster sequence (longest common
  substring), max and mean over the seeds, target <= 5; and the same with
  repeats collapsed (a run of one cluster counted once: dwelling in a pose
  is not playback);
- time: learning from the clip's key frames + generating 60 s, median of
  20, one core (retargeting and key-frame extraction cached / excluded).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mscript.demos import read_demo  # noqa: E402
from mscript.models import DEFAULT_GAMMA, DEFAULT_VIGILANCE, generate, learn  # noqa: E402
from mscript.retarget import Cache, retarget  # noqa: E402
from mscript.robots import load_robot  # noqa: E402

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "demos" / "bandai1"
CLIPS = {"punch": "dataset-1_punch_normal_001.bvh", "dance": "dataset-1_dance-short_normal_001.bvh"}
SEEDS = range(20)
DURATION = 60.0
EVERY = 8


def keyframes(path, how: str):
    """``(times (k,), q (k, d), description)`` of a dense JointPath."""
    if how == "real":
        try:
            from mscript.keyframes import extract_keyframes  # type: ignore[attr-defined]
        except ImportError:
            try:
                from mscript.keyframes.motion import extract_keyframes
            except ImportError:
                extract_keyframes = None
        if extract_keyframes is not None:
            k = extract_keyframes(path)
            return np.asarray(k.times), np.asarray(k.q), "mscript.keyframes (Lowe + Fuzzy ART)"
        print("mscript.keyframes is not available: placeholder key frames (every 8th frame)")
    idx = np.arange(0, path.n_frames, EVERY)
    return path.times[idx] - path.times[0], path.q[idx], f"placeholder: every {EVERY}th frame"


def longest_common_run(gen: np.ndarray, src: np.ndarray) -> int:
    """Length of the longest common substring of two int sequences."""
    best, prev = 0, np.zeros(len(src) + 1, dtype=np.int64)
    for x in gen:
        cur = np.zeros_like(prev)
        cur[1:] = np.where(src == x, prev[:-1] + 1, 0)
        best = max(best, int(cur.max()))
        prev = cur
    return best


def collapse(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a[np.r_[True, a[1:] != a[:-1]]] if len(a) else a


def transition_counts(ids: np.ndarray, k: int) -> np.ndarray:
    c = np.zeros((k, k))
    np.add.at(c, (ids[:-1], ids[1:]), 1)
    return c


def tv_distance(counts: np.ndarray, walk: np.ndarray) -> float:
    rows = counts.sum(axis=1)
    m = rows > 0
    tv = 0.5 * np.abs(counts[m] / rows[m, None] - walk[m]).sum(axis=1)
    return float((tv * rows[m]).sum() / rows.sum())


def evaluate(name: str, times, q, robot, vigilance: float, gamma: float, verbose: bool = True) -> dict:
    model = learn([(times, q)], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
    src = model.sequences[0]
    tvs, runs, cruns, inside, n_keys = [], [], [], True, []
    pooled = np.zeros((model.k, model.k))
    lo, hi = np.maximum(q.min(axis=0), robot.lower), np.minimum(q.max(axis=0), robot.upper)
    for seed in SEEDS:
        gt, gq, ids = generate(model, DURATION, seed)
        c = transition_counts(ids, model.k)
        pooled += c
        tvs.append(tv_distance(c, model.walk))
        runs.append(longest_common_run(ids, src))
        cruns.append(longest_common_run(collapse(ids), collapse(src)))
        inside &= bool(np.all(gq >= lo) and np.all(gq <= hi))
        n_keys.append(len(ids))
    res = dict(k=model.k, tv=float(np.mean(tvs)), tv_pooled=tv_distance(pooled, model.walk), inside=inside,
               run_max=max(runs), run_mean=float(np.mean(runs)), crun_max=max(cruns),
               crun_mean=float(np.mean(cruns)), keys=float(np.mean(n_keys)), model=model)
    if verbose:
        selfs = np.trace(model.counts) / model.counts.sum()
        print(f"{name}: {len(times)} key frames over {times[-1]:.1f} s -> {model.k} clusters "
              f"(populations {sorted(model.populations.tolist(), reverse=True)}), "
              f"{int(model.counts.sum())} transitions, {selfs:.0%} of them self-transitions, "
              f"dead ends: {model.dead_ends.tolist() or 'none'}")
        print(f"  60 s motions, seeds 0-19: {res['keys']:.0f} key frames each on average")
        print(f"  TV distance to the learned graph: mean per motion {res['tv']:.3f} (target < 0.15), "
              f"20 motions pooled {res['tv_pooled']:.3f}")
        print(f"  all key postures within the demonstrated range of every joint (and the limits): {inside}")
        print(f"  longest verbatim run of the source's cluster sequence: max {res['run_max']}, "
              f"mean {res['run_mean']:.1f} key frames (target <= 5); with repeats collapsed: "
              f"max {res['crun_max']}, mean {res['crun_mean']:.1f}")
    return res


def timing(times, q, robot, vigilance: float, gamma: float) -> float:
    """Median seconds of learn + generate 60 s."""
    generate(learn([(times, q)], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper), DURATION, 0)
    samples = []
    for seed in range(20):
        t0 = time.perf_counter()
        m = learn([(times, q)], vigilance, gamma=gamma, lower=robot.lower, upper=robot.upper)
        generate(m, DURATION, seed)
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vigilance", type=float, default=DEFAULT_VIGILANCE)
    ap.add_argument("--gamma", type=float, default=DEFAULT_GAMMA)
    ap.add_argument("--keyframes", choices=("real", "every"), default="real")
    ap.add_argument("--sweep", action="store_true", help="also print a vigilance x gamma table for the dance")
    args = ap.parse_args()

    robot = load_robot("g1")
    cache = Cache.default()
    print(f"g1, Gaussian ART vigilance {args.vigilance:g}, gamma {args.gamma:g} rad; "
          f"{len(SEEDS)} seeds x {DURATION:.0f} s")
    data = {}
    for name, file in CLIPS.items():
        path = retarget(read_demo(DEMOS / file), robot, cache=cache)
        times, q, how = keyframes(path, args.keyframes)
        data[name] = (times, q)
        print(f"\n{name} ({file}, {path.duration:.1f} s, {path.n_frames} frames; key frames: {how})")
        evaluate(name, times, q, robot, args.vigilance, args.gamma)

    t = timing(*data["dance"], robot, args.vigilance, args.gamma)
    print(f"\nlearn from the {data['dance'][0][-1]:.0f} s dance's key frames + generate 60 s: "
          f"{t * 1e3:.1f} ms (median of 20, one core; the 300 ms budget also covers timing)")

    if args.sweep:
        print("\ndance sweep: vigilance x gamma -> clusters, TV mean, verbatim max/mean, collapsed max/mean")
        for gamma in (0.7, 1.0, 1.5, 2.0):
            for vig in (1e-3, 1e-2, 1e-1):
                r = evaluate("dance", *data["dance"], robot, vig, gamma, verbose=False)
                print(f"  gamma {gamma:<4g} vigilance {vig:<6g}: k {r['k']:3d}  TV {r['tv']:.3f}  "
                      f"verbatim {r['run_max']:3d}/{r['run_mean']:5.1f}  collapsed {r['crun_max']:3d}/"
                      f"{r['crun_mean']:5.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
