"""Key-frame benchmark: every non-walk clip in ../shared/demos, retargeted to G1 (cached).

Per clip: dense frames, then

* ``ours``: the default (:class:`KeyframeOptions`): the paper's Lowe + Fuzzy
  ART, then the error-bounded refinement. Key frames, compression (dense /
  key), and the playback error from the key frames against the dense
  motion: the worst joint's RMS and the largest error of any joint at any
  frame (degrees). ``*``: meets all targets, ``!``: breaks an error bound;
* ``uni@ours``: uniform subsampling with as many key frames as ours (RMS, max);
* ``paper``: Lowe + Fuzzy ART alone (``refine=False``): keys, RMS, max;
* ``uni@paper`` and ``dp@paper``: uniform subsampling and Douglas-Peucker
  with as many key frames as the paper's method (RMS, max). Douglas-Peucker
  here splits, over all joints at once, the segment farthest from its chord
  (in the same time-angle plane as Lowe's method) until it has that many.

Every method is played back the same way: the timing stage's path through
the key postures (the clamped C2 cubic spline, flattened where it would
leave G1's position limits: :func:`mscript.keyframes.timing_path`), which
is what the robot plays. Targets: compression >= 8x with RMS
<= 3 deg and max <= 8 deg on every joint, and the extraction of a 60 s clip
(the 63 s dance) under 100 ms (best of 7 after one warm-up run, wall clock
and CPU time; measure with OMP_NUM_THREADS=1, and on a shared machine read
the CPU time).

``--bounds`` adds a lower bound on the key frames any placement needs for
3/8 deg (see :func:`lower_bound`) and, for clips of at most ``--exhaustive``
frames (default 60), whether any choice of ``n // 8`` keys keeps both bounds
with the plain spline (exhaustive search: whether 8x is possible at all).
It takes two to four minutes (the 4 million key sets of the 59-frame clip).

``--natural-ends`` (with ``--bounds``) repeats a failed exhaustive search
with natural spline ends (zero end curvature, free end slopes), to tell
whether the clamped ends are what makes 8x impossible.

    python bench/bench_keyframes.py [--robot g1] [--cache DIR] [--bounds] [--exhaustive 60] [--natural-ends]
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mscript.demos import SUPPORTED_EXTENSIONS, read_demo  # noqa: E402
from mscript.keyframes import KeyframeOptions, as_curve, extract_keyframes, timing_path  # noqa: E402
from mscript.keyframes.refine import _hermite, _window_slopes  # noqa: E402
from mscript.retarget import Cache, retarget  # noqa: E402
from mscript.robots import load_robot  # noqa: E402

DEMOS = REPO.parent / "shared" / "demos"
#: Walks (by the MANIFEST's description): excluded, as the brief says.
WALKS = ("dataset-1_walk_normal_001.bvh", "neutral_01_000.bvh", "131_01.bvh")
TARGET_COMPRESSION, TARGET_RMS, TARGET_MAX, TARGET_MS = 8.0, 3.0, 8.0, 100.0
LONG_CLIP = "dataset-1_dance-short_normal_001.bvh"


def clips() -> list[Path]:
    return sorted(p for p in DEMOS.rglob("*") if p.suffix.lower() in SUPPORTED_EXTENSIONS
                  and p.suffix.lower() == ".bvh" and p.name not in WALKS)


def playback_error(path, keys: np.ndarray, limits) -> tuple[float, float]:
    """(worst joint RMS, largest error) in degrees of the timing stage's path through ``path.q[keys]``."""
    t = np.asarray(path.times, float)
    d = np.degrees(timing_path(t[keys], path.q[keys], t, *limits) - path.q)
    return float(np.sqrt((d ** 2).mean(axis=0)).max()), float(np.abs(d).max())


def uniform_keys(n: int, k: int) -> np.ndarray:
    """``k`` frames of ``n`` evenly spread, ends included."""
    return np.unique(np.rint(np.linspace(0, n - 1, max(k, 2))).astype(int))


def dp_keys(path, k: int, angular_speed: float = 90.0) -> np.ndarray:
    """Douglas-Peucker to exactly ``k`` frames over all joints: split the segment whose farthest point (any
    joint, perpendicular distance in the time-angle plane of :func:`as_curve`) is farthest, until ``k``."""
    x, y = as_curve(path.times, path.q, angular_speed)
    n = len(x)

    def farthest(i, j):
        if j - i < 2:
            return None
        dx, dy = x[j] - x[i], y[j] - y[i]
        px, py = x[i + 1:j, None] - x[i], y[i + 1:j] - y[i]
        d = (np.abs(dx * py - dy * px) / np.maximum(np.hypot(dx, dy), 1e-12)).max(axis=1)
        m = int(np.argmax(d))
        return (-float(d[m]), i, j, i + 1 + m)

    keys = {0, n - 1}
    heap = [s for s in [farthest(0, n - 1)] if s]
    while len(keys) < k and heap:
        _, i, j, m = heapq.heappop(heap)
        keys.add(m)
        heap.extend(s for s in (farthest(i, m), farthest(m, j)) if s)
        heapq.heapify(heap)
    return np.array(sorted(keys))


# ------------------------------------------------------------------ feasibility


def lower_bound(path, rms: float = TARGET_RMS, mx: float = TARGET_MAX, max_frames: int = 600) -> int | None:
    """A lower bound on the key frames of ANY piecewise-cubic playback through key postures (the spline's
    included: it is one) that keeps every joint within ``rms`` RMS and ``mx`` at every frame.

    Relaxation: each piece between two keys may be any cubic through its two
    end postures (two free coefficients per joint, no continuity). For a
    piece, the least-squares cubic gives the smallest squared error any such
    cubic can have; its RMS over the piece's frames is also at most the max
    error of any cubic (RMS <= max). So a piece is possible only if, for
    every joint, that RMS is <= ``mx``, and a set of pieces only if, for each
    joint, their least squared errors sum to <= ``n rms^2``. A dynamic
    programme over the last key then gives, per joint, the fewest keys with
    possible pieces and a squared error within budget; the largest over the
    joints is the bound. It ignores the spline's continuity, so the true
    optimum can be far above it. ``None`` for clips over ``max_frames``
    frames (the table of pieces is ``n^2`` per joint).
    """
    t = np.asarray(path.times, float)
    y = np.degrees(np.asarray(path.q, float))
    y = y[:, np.ptp(y, axis=0) > 0]
    n, J = y.shape
    if J == 0 or n <= 2:
        return min(n, 2)
    if n > max_frames:
        return None
    top = n - 1
    sse = np.full((n, top + 1, J), np.inf)       # sse[i, L]: least squared error of the piece i .. i + L
    sse[:-1, 1] = 0.0
    sse[:-2, 2] = 0.0                            # one interior frame, two free coefficients
    for L in range(3, top + 1):
        i = np.arange(n - L)
        k = i[:, None] + np.arange(1, L)[None, :]
        u = (t[k] - t[i, None]) / (t[i + L] - t[i])[:, None]
        r = y[k] - y[i][:, None] - (y[i + L] - y[i])[:, None] * u[..., None]
        b1 = u * (1 - u)
        b2 = b1 * u
        a11, a12, a22 = (b1 * b1).sum(1), (b1 * b2).sum(1), (b2 * b2).sum(1)
        r1, r2 = np.einsum("ml,mlj->mj", b1, r), np.einsum("ml,mlj->mj", b2, r)
        det = (a11 * a22 - a12 ** 2)[:, None]
        proj = (a22[:, None] * r1 ** 2 - 2 * a12[:, None] * r1 * r2 + a11[:, None] * r2 ** 2) / det
        sse[i, L] = np.maximum((r ** 2).sum(1) - proj, 0.0)
    inner = np.maximum(np.arange(top + 1) - 1, 1)[None, :, None]
    ok = (sse / inner <= mx ** 2 + 1e-9).all(axis=2)
    cost = np.where(ok[:, :, None], sse, np.inf)
    f = np.full((n, J), np.inf)
    f[0] = 0.0
    first = np.zeros(J, dtype=int)
    keys = 1
    while (first == 0).any() and keys < n:
        keys += 1
        g = np.full((n, J), np.inf)
        for L in range(1, top + 1):
            np.minimum(g[L:], f[:n - L] + cost[:n - L, L], out=g[L:])
        f = g
        first[(first == 0) & (f[-1] <= n * rms ** 2)] = keys
    first[first == 0] = n
    return int(first.max())


def exhaustive_feasible(path, k: int, rms: float = TARGET_RMS, mx: float = TARGET_MAX,
                        batch: int = 4000, ends: str = "clamped") -> tuple[bool, float]:
    """Whether some choice of ``k`` key frames (ends included) keeps both bounds with the plain spline,
    by trying every one; also the best ``max(worst max / mx, worst RMS / rms)`` found (<= 1: feasible).

    ``ends``: ``"clamped"`` (zero end slopes, what the robot plays) or ``"natural"`` (zero end
    curvature: free end slopes, for a clip that ends mid-motion)."""
    t = np.asarray(path.times, float)
    y = np.degrees(np.asarray(path.q, float))
    y = y[:, np.ptp(y, axis=0) > 0]
    n = len(t)
    best = np.inf
    combos = itertools.combinations(range(1, n - 1), k - 2)
    while True:
        chunk = np.array(list(itertools.islice(combos, batch)), dtype=np.intp).reshape(-1, k - 2)
        if not len(chunk):
            return bool(best <= 1.0), float(best)
        keys = np.column_stack([np.zeros(len(chunk), np.intp), chunk, np.full(len(chunk), n - 1)])
        err = _batch_spline_error(t, y, keys, ends)
        score = np.maximum(err.max(axis=(1, 2)) / mx, np.sqrt((err ** 2).mean(axis=1)).max(axis=1) / rms)
        best = min(best, float(score.min()))
        if best <= 1.0:
            return True, best


def _batch_spline_error(t, y, keys, ends: str = "clamped"):
    """``(B, n, J)`` absolute errors of the clamped (or natural) splines through ``y[keys[b]]`` (``keys``
    ``(B, K)``): the knot slopes by a Thomas solver, vectorized over the ``B`` key sets and ``J`` joints."""
    B, K = keys.shape
    x, v = t[keys], y[keys]                                   # (B, K), (B, K, J)
    h = np.diff(x, axis=1)
    if ends == "natural":
        m = _natural_slopes(x, v)
    else:
        rest = np.zeros((B, v.shape[2]))
        m = _window_slopes(x, v, rest, rest)                  # zero end slopes: at rest at both ends
    f = np.arange(len(t))
    idx = np.clip((keys[:, None, :] <= f[None, :, None]).sum(-1) - 1, 0, K - 2)
    bi = np.arange(B)[:, None]
    x0, hh = x[bi, idx], h[bi, idx][..., None]
    u = ((t[None, :] - x0)[..., None]) / hh
    val = _hermite(u, hh, v[bi, idx], v[bi, idx + 1], m[bi, idx], m[bi, idx + 1])
    return np.abs(val - y[None])


def _natural_slopes(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Knot slopes ``(B, K, J)`` of the natural C2 cubic splines (zero curvature at both ends) through
    ``v`` ``(B, K, J)`` at ``x`` ``(B, K)``: the full tridiagonal system by Thomas' algorithm, vectorized
    over the ``B`` key sets and ``J`` joints (a loop over the ``K`` knots only)."""
    B, K, J = v.shape
    h = np.diff(x, axis=1)[..., None]                          # (B, K-1, 1)
    d = np.diff(v, axis=1) / h
    sub, dia, sup = np.zeros((B, K, 1)), np.zeros((B, K, 1)), np.zeros((B, K, 1))
    rhs = np.zeros((B, K, J))
    sub[:, 1:-1], sup[:, 1:-1] = 1 / h[:, :-1], 1 / h[:, 1:]
    dia[:, 1:-1] = 2 * (1 / h[:, :-1] + 1 / h[:, 1:])
    rhs[:, 1:-1] = 3 * (d[:, :-1] / h[:, :-1] + d[:, 1:] / h[:, 1:])
    dia[:, 0], sup[:, 0], rhs[:, 0] = 2 / h[:, 0], 1 / h[:, 0], 3 * d[:, 0] / h[:, 0]
    sub[:, -1], dia[:, -1], rhs[:, -1] = 1 / h[:, -1], 2 / h[:, -1], 3 * d[:, -1] / h[:, -1]
    cp, dp = np.zeros_like(sup), np.zeros_like(rhs)
    cp[:, 0], dp[:, 0] = sup[:, 0] / dia[:, 0], rhs[:, 0] / dia[:, 0]
    for i in range(1, K):
        den = dia[:, i] - sub[:, i] * cp[:, i - 1]
        cp[:, i], dp[:, i] = sup[:, i] / den, (rhs[:, i] - sub[:, i] * dp[:, i - 1]) / den
    m = np.empty_like(rhs)
    m[:, -1] = dp[:, -1]
    for i in range(K - 2, -1, -1):
        m[:, i] = dp[:, i] - cp[:, i] * m[:, i + 1]
    return m


# ------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--cache", default=None, help="retarget cache folder (default: the user cache)")
    ap.add_argument("--bounds", action="store_true", help="add lower bounds (slow: a few minutes)")
    ap.add_argument("--exhaustive", type=int, default=60, metavar="N",
                    help="with --bounds: exhaustive search on clips of at most N frames")
    ap.add_argument("--natural-ends", action="store_true",
                    help="with --bounds: where the exhaustive search fails, search again with natural "
                         "(free-slope) spline ends")
    args = ap.parse_args(argv)
    robot = load_robot(args.robot)
    cache = Cache(Path(args.cache)) if args.cache else Cache.default()
    ours, paper = KeyframeOptions(), KeyframeOptions(refine=False)
    limits = (robot.lower, robot.upper)
    d = ours
    print(f"robot {robot.name}; defaults: angular_speed {d.angular_speed} deg/s, floor {d.floor} deg, "
          f"window {d.window} s (vigilance = 1 - window/duration), alpha {d.alpha}, beta {d.beta}, "
          f"interpolation {d.interpolation}, tolerances {d.rms_tolerance}/{d.max_tolerance} deg")
    head = (f"{'clip':42s} {'frames':>6s} | {'ours: keys':>10s} {'x':>5s} {'rms':>5s} {'max':>5s}  {'ms':>4s}"
            f" | {'uni@ours':>8s} {'max':>5s} | {'paper':>5s} {'rms':>5s} {'max':>5s} | {'uni@paper':>9s} {'max':>5s}"
            f" | {'dp@paper':>8s} {'max':>5s}")
    if args.bounds:
        head += f" | {'bound':>5s} {'8x?':>4s}"
    print(head)
    rows = meets = within = 0
    ours_beat_uni = paper_beat_uni = paper_beat_dp = 0
    keys_total = paper_total = 0
    long_path = None
    natural_notes: list[str] = []
    t0 = time.time()
    for clip in clips():
        path = retarget(read_demo(clip), robot, cache=cache)
        if clip.name == LONG_CLIP:
            long_path = path
        s = time.perf_counter()
        m = extract_keyframes(path, ours, source=str(clip), position_limits=limits)
        ms = 1e3 * (time.perf_counter() - s)
        err = m.error(path)
        ok = err.worst_rms_deg <= TARGET_RMS + 1e-9 and err.worst_max_deg <= TARGET_MAX + 1e-9
        good = ok and m.compression >= TARGET_COMPRESSION
        rows += 1
        meets += good
        within += ok
        keys_total += m.n_keyframes
        u_rms, u_max = playback_error(path, uniform_keys(path.n_frames, m.n_keyframes), limits)
        ours_beat_uni += err.worst_rms_deg < u_rms
        p = extract_keyframes(path, paper, source=str(clip))
        paper_total += p.n_keyframes
        p_rms, p_max = playback_error(path, p.indices, limits)
        pu_rms, pu_max = playback_error(path, uniform_keys(path.n_frames, p.n_keyframes), limits)
        pd_rms, pd_max = playback_error(path, dp_keys(path, p.n_keyframes, paper.angular_speed), limits)
        paper_beat_uni += p_rms < pu_rms
        paper_beat_dp += p_rms < pd_rms
        flag = "*" if good else (" " if ok else "!")
        line = (f"{clip.parent.name + '/' + clip.name:42.42s} {path.n_frames:6d} | {m.n_keyframes:10d} "
                f"{m.compression:5.1f} {err.worst_rms_deg:5.2f} {err.worst_max_deg:5.1f}{flag} {ms:4.0f}"
                f" | {u_rms:8.2f} {u_max:5.1f} | {p.n_keyframes:5d} {p_rms:5.2f} {p_max:5.1f}"
                f" | {pu_rms:9.2f} {pu_max:5.1f} | {pd_rms:8.2f} {pd_max:5.1f}")
        if args.bounds:
            lb = lower_bound(path)
            need = path.n_frames // int(TARGET_COMPRESSION)
            verdict = "no" if lb is not None and lb > need else "?"
            if verdict == "?" and path.n_frames <= args.exhaustive:
                feasible, best = exhaustive_feasible(path, max(need, 2))
                verdict = "yes" if feasible else "no"
                if not feasible and args.natural_ends:
                    nat, nbest = exhaustive_feasible(path, max(need, 2), ends="natural")
                    natural_notes.append(f"{clip.name}: {need} keys, clamped best {best:.3f}x the bounds, "
                                         f"natural ends {'feasible' if nat else f'best {nbest:.3f}x'}")
            line += f" | {lb if lb is not None else '-':>5} {verdict:>4s}"
        print(line, flush=True)
    print(f"({rows} clips, {time.time() - t0:.1f} s; * = meets all targets (>= {TARGET_COMPRESSION:g}x, "
          f"RMS <= {TARGET_RMS:g}, max <= {TARGET_MAX:g} deg), ! = error bound broken; ms = extraction)")
    print(f"  ours : {keys_total} key frames in all; {meets}/{rows} clips meet all targets; {within}/{rows} "
          f"within the error bounds; lower RMS than uniform at the same count on {ours_beat_uni}/{rows}")
    print(f"  paper: {paper_total} key frames in all; lower RMS than uniform at the same count on "
          f"{paper_beat_uni}/{rows}, than Douglas-Peucker on {paper_beat_dp}/{rows}")
    if args.bounds:
        print("  bound: fewest keys any piecewise-cubic playback through key postures needs for 3/8 deg "
              "(a relaxation; see lower_bound). 8x? no = impossible (bound > n/8, or exhaustive search), "
              "yes = possible (exhaustive), ? = not decided")
        for note in natural_notes:
            print(f"  exhaustive, {note}")
    if long_path is not None:
        extract_keyframes(long_path, ours, position_limits=limits)          # warm-up
        wall, cpu = [], []
        for _ in range(7):
            s, c = time.perf_counter(), time.process_time()
            extract_keyframes(long_path, ours, position_limits=limits)
            wall.append(1e3 * (time.perf_counter() - s))
            cpu.append(1e3 * (time.process_time() - c))
        wall.sort()
        print(f"  extraction of the {long_path.duration:.0f} s clip ({long_path.n_frames} frames): best "
              f"{wall[0]:.0f} ms, median {wall[3]:.0f} ms wall clock, best {min(cpu):.0f} ms CPU, of 7 "
              f"(target < {TARGET_MS:g} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
