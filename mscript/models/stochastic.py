"""The stochastic motion model (paper sections 5.2 and 6.2).

Learning (:func:`learn`), from one or more *sources* (each a key-frame
sequence: key times and key postures of one demo or action):

1. all key postures are clustered by posture with Gaussian ART
   (:mod:`mscript.models.gaussian_art`), sources in the order given, key
   frames in time order;
2. each source's key-frame sequence is rewritten as a cluster sequence;
3. transitions between consecutive key frames of a source are counted into a
   ``(k, k)`` matrix and normalised per row: the weighted directed graph of
   paper figure 11. Each edge keeps every interval (seconds between the two
   key frames) it was observed with. The start distribution counts the
   cluster of each source's first key frame.

Generation (:func:`generate`, paper 6.2): a start cluster, then each next
cluster drawn from the current one's outgoing transition probabilities;
every key posture drawn from its cluster's Gaussian, kept inside the joint
limits and the demonstrated range of every joint; every interval drawn
uniformly from the intervals observed on that edge; until the requested
duration is reached.

**Posture features.** Gaussian ART sees the *moving* joints only (those
whose demonstrated range over all key frames exceeds ``1e-9`` rad; the others
are constant and are generated at their one value), in plain radians: no
per-joint scaling, so a radian of shoulder and a radian of waist weigh the
same and the large joints that shape a posture dominate, as they do to the
eye. ``gamma`` is then the initial standard deviation of a new cluster in
radians per joint, and a new cluster accepts a posture at a Euclidean
joint-space distance of at most ``gamma * sqrt(-2 ln vigilance)``.
The match ``exp(-1/2 sum z^2)`` of a learned cluster sums over all
``d_active`` moving joints, so a typical member scores about
``exp(-d_active / 2)``: the vigilance must be small when many joints move
(the default suits the 10-20 moving joints of an upper-body motion).
The defaults (``DEFAULT_GAMMA = 1.5`` rad, ``DEFAULT_VIGILANCE = 0.01``)
come from ``bench/bench_stochastic.py`` on the Bandai dance and punch clips
retargeted to g1 (about 15 clusters for the 63 s dance).

**Source ends and dead ends.** A source's last key frame has no successor:
the source *ended* there. Each end is counted as an observation like a
transition (``ends[c]`` per cluster), and where it was observed the walk may
*jump*: from cluster ``c`` it follows a learned edge with probability
``out_c / (out_c + ends_c)`` and jumps with probability
``ends_c / (out_c + ends_c)`` (``out_c`` = learned transitions leaving ``c``).
A *dead end* (a cluster with no outgoing transition: only sources' last key
frames lie in it) therefore always jumps, and an end-of-source trap (the
closing pose with only self-transitions, or a loop of clusters that is only
seen at the end) is left as often as the source was seen to leave it. Where
to:

* ``dead_end="restart"`` (the default): to the start distribution restricted
  to clusters with outgoing transitions, i.e. the dance begins again. Every
  cluster lies on some source's path from its start to its end, so the walk
  can reach every cluster again and never gets stuck.
* ``dead_end="nearest"``: to the cluster with the closest mean posture (RMS
  joint angle) among the other clusters with outgoing transitions (none:
  as "restart"): the smallest posture change, but the walk may then stay
  among the clusters near the end of the source.

A jump's interval is drawn from all intervals observed in the sources.
:attr:`StochasticModel.walk` is the transition matrix generation samples:
``(counts + ends * jumps) / (out + ends)`` per row; it equals
:attr:`StochasticModel.transitions` on every row without an end.

**Seeds.** Every random draw comes from ``numpy.random.Generator(PCG64(seed))``;
the same model, seed, duration and limits give the same arrays bit for bit.
``seed=None`` means a fresh seed from the operating system:
:func:`resolve_seed` turns it into an int the caller can print and pass
again to repeat a motion.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from mscript.errors import MscriptError
from mscript.models.gaussian_art import Clusters, GaussianART

__all__ = [
    "StochasticModel", "Generated", "learn", "generate", "generate_motion", "resolve_seed",
    "DEFAULT_VIGILANCE", "DEFAULT_GAMMA", "DEAD_END_POLICIES",
]

#: Default Gaussian ART vigilance (scripts may set their own).
DEFAULT_VIGILANCE = 0.01
#: Default initial standard deviation of a new cluster, rad per joint.
DEFAULT_GAMMA = 1.5
#: Where a walk jumps at a source's end (and so from a dead end); the first is the default.
DEAD_END_POLICIES = ("restart", "nearest")
#: Joints whose demonstrated range is at most this (rad) are constant.
CONSTANT_RANGE = 1e-9
#: Redraws of an out-of-range joint value before it is clipped.
RESAMPLE_ROUNDS = 8


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class StochasticModel:
    """A learned stochastic motion model. Arrays are read-only.

    ``k`` clusters, ``d`` joints, ``n`` key frames over all sources.

    Attributes:
        clusters: the Gaussian ART result over the active joints (radians);
            ``labels`` ``(n,)`` over all key frames, sources concatenated.
        means: ``(k, d)`` cluster mean postures, rad (constant joints: their value).
        stds: ``(k, d)`` cluster standard deviations, rad (constant joints: 0).
        counts: ``(k, k)`` int, transitions observed from cluster ``i`` to ``j``.
        transitions: ``(k, k)`` learned probabilities ``counts / row sums``;
            a dead end's row is all zeros.
        ends: ``(k,)`` int, sources whose last key frame lies in each cluster.
        jumps: ``(k, k)`` where the walk jumps to from each cluster at a
            source end (the dead-end policy); rows sum to 1.
        walk: ``(k, k)`` what generation samples,
            ``(counts + ends[:, None] * jumps) / (out + ends)[:, None]``; rows sum to 1.
        start: ``(k,)`` probability that a source starts in each cluster.
        intervals: ``(i, j)`` -> ``(m,)`` seconds between consecutive key frames
            observed on that edge, in the order seen.
        sequences: per source, ``(k_i,)`` int, its key frames' clusters.
        demo_min, demo_max: ``(d,)`` rad, the demonstrated range of every
            joint over all key frames.
        lower, upper: ``(d,)`` rad, the joint limits given to :func:`learn`
            (``-inf`` / ``inf`` when not given).
        active: ``(d,)`` bool, the joints that move (the clustering features).
        vigilance, gamma: the Gaussian ART settings (gamma in rad).
        dead_end: the dead-end policy, one of :data:`DEAD_END_POLICIES`.
        joint_names: ``(d,)`` names, when the sources had them, else ``()``.
    """

    clusters: Clusters
    means: np.ndarray
    stds: np.ndarray
    counts: np.ndarray
    transitions: np.ndarray
    ends: np.ndarray
    jumps: np.ndarray
    walk: np.ndarray
    start: np.ndarray
    intervals: Mapping[tuple[int, int], np.ndarray]
    sequences: tuple[np.ndarray, ...]
    demo_min: np.ndarray
    demo_max: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    active: np.ndarray
    vigilance: float
    gamma: float
    dead_end: str
    joint_names: tuple[str, ...] = ()

    @property
    def k(self) -> int:
        """Number of clusters."""
        return int(self.means.shape[0])

    @property
    def d(self) -> int:
        """Number of joints."""
        return int(self.means.shape[1])

    @property
    def populations(self) -> np.ndarray:
        """``(k,)`` int, key frames per cluster."""
        return self.clusters.counts

    @property
    def dead_ends(self) -> np.ndarray:
        """``(m,)`` int, the clusters with no outgoing transition."""
        return np.flatnonzero(self.counts.sum(axis=1) == 0)

    @property
    def all_intervals(self) -> np.ndarray:
        """``(n - n_sources,)`` every observed interval, seconds (edges in row-major order)."""
        parts = [self.intervals[e] for e in sorted(self.intervals)]
        return np.concatenate(parts) if parts else np.zeros(0)

    def __repr__(self) -> str:
        return (f"StochasticModel({self.k} clusters over {self.d} joints, "
                f"{int(self.counts.sum())} transitions, {len(self.sequences)} sources, "
                f"vigilance={self.vigilance}, gamma={self.gamma})")


@dataclass(frozen=True, eq=False)
class Generated:
    """A generated key-frame motion.

    Attributes:
        times: ``(m,)`` seconds, ``times[0] == 0``, strictly increasing,
            ``times[-1] >= duration`` and ``times[-2] < duration``.
        postures: ``(m, d)`` rad, key postures.
        cluster_ids: ``(m,)`` int, the cluster each key posture was drawn from.
        seed: the seed used (an int, also when a fresh one was chosen).
    """

    times: np.ndarray
    postures: np.ndarray
    cluster_ids: np.ndarray
    seed: int


def _source_arrays(source: Any, index: int) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """``(times (k,), q (k, d), joint_names)`` of one source: a pair or a KeyframeMotion-like."""
    if hasattr(source, "times") and hasattr(source, "q"):
        times, q = source.times, source.q
        names = tuple(getattr(source, "joint_names", ()) or ())
    else:
        try:
            times, q = source
        except (TypeError, ValueError):
            raise MscriptError(f"source {index}: expected (key_times, key_postures) or a key-frame motion, "
                               f"got {type(source).__name__}") from None
        names = ()
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    if times.ndim != 1 or q.ndim != 2 or q.shape[0] != times.shape[0] or times.shape[0] == 0:
        raise MscriptError(f"source {index}: key times must be (k,) and key postures (k, d) with k >= 1, "
                           f"got {times.shape} and {q.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(q))):
        raise MscriptError(f"source {index}: key times and postures must be finite")
    if np.any(np.diff(times) <= 0):
        bad = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise MscriptError(f"source {index}: key times must increase strictly "
                           f"(key frame {bad + 1} at {times[bad + 1]} s follows {times[bad]} s)")
    return times, q, names


def _limits(value: np.ndarray | None, d: int, fill: float, what: str) -> np.ndarray:
    if value is None:
        return np.full(d, fill)
    a = np.asarray(value, dtype=float)
    if a.shape != (d,):
        raise MscriptError(f"{what} joint limits must have shape ({d},), got {a.shape}")
    return a


def learn(sequences: Sequence[Any], vigilance: float = DEFAULT_VIGILANCE, *,
          gamma: float = DEFAULT_GAMMA, sigma_min: float = 0.0,
          lower: np.ndarray | None = None, upper: np.ndarray | None = None,
          dead_end: str = "restart", joint_names: Sequence[str] | None = None) -> StochasticModel:
    """Learn a stochastic motion model from key-frame sequences.

    Args:
        sequences: the sources, each ``(key_times (k_i,) s, key_postures (k_i, d) rad)``
            or an object with ``times``, ``q`` (and optionally ``joint_names``),
            such as a ``KeyframeMotion``; all with the same ``d``.
        vigilance: Gaussian ART vigilance in ``(0, 1]``; higher, more clusters.
        gamma: initial standard deviation of a new cluster, rad per joint.
        sigma_min: floor on cluster standard deviations, rad (``<= gamma``).
        lower, upper: ``(d,)`` joint limits, rad; None: unbounded (generation
            still stays inside the demonstrated range).
        dead_end: where a walk jumps at a source's end and from a dead end,
            ``"restart"`` or ``"nearest"`` (see the module docs).
        joint_names: ``(d,)`` names; default: those of the sources, if any.

    Raises:
        MscriptError: no sources, mismatched shapes, non-increasing key
            times, fewer than two key frames in every source (no transition
            to learn), or bad settings.
    """
    if dead_end not in DEAD_END_POLICIES:
        raise MscriptError(f"unknown dead-end policy '{dead_end}' (expected one of: {', '.join(DEAD_END_POLICIES)})")
    sources = [_source_arrays(s, i) for i, s in enumerate(sequences)]
    if not sources:
        raise MscriptError("a stochastic model needs at least one source")
    d = sources[0][1].shape[1]
    for i, (_, q, _) in enumerate(sources):
        if q.shape[1] != d:
            raise MscriptError(f"source {i} has {q.shape[1]} joints, source 0 has {d}")
    if all(len(t) < 2 for t, _, _ in sources):
        raise MscriptError("a stochastic model needs a source with at least two key frames (no transition to learn)")
    names = tuple(joint_names) if joint_names is not None else next((n for _, _, n in sources if n), ())
    if names and len(names) != d:
        raise MscriptError(f"{len(names)} joint names for {d} joints")
    art = GaussianART(vigilance=vigilance, gamma=gamma, sigma_min=sigma_min)  # validates settings

    q_all = np.concatenate([q for _, q, _ in sources])
    demo_min, demo_max = q_all.min(axis=0), q_all.max(axis=0)
    active = (demo_max - demo_min) > CONSTANT_RANGE
    d_active = int(active.sum())
    if d_active:
        clusters = art.fit(q_all[:, active])
    else:  # nothing moves: one cluster holds every key frame
        n = len(q_all)
        clusters = Clusters(_readonly(np.zeros((1, 0))), _readonly(np.zeros((1, 0))),
                            _readonly(np.array([n])), _readonly(np.zeros(n, dtype=np.int64)))
    k = clusters.k

    means = np.repeat(demo_min[None], k, axis=0)
    stds = np.zeros((k, d))
    means[:, active] = clusters.means
    stds[:, active] = clusters.stds

    # Rewrite each source as a cluster sequence; count transitions and intervals.
    labels = clusters.labels
    bounds = np.cumsum([0] + [len(t) for t, _, _ in sources])
    seqs = tuple(_readonly(labels[a:b]) for a, b in zip(bounds[:-1], bounds[1:]))
    src = np.concatenate([s[:-1] for s in seqs])
    dst = np.concatenate([s[1:] for s in seqs])
    dt = np.concatenate([np.diff(t) for t, _, _ in sources])
    counts = np.zeros((k, k), dtype=np.int64)
    np.add.at(counts, (src, dst), 1)
    edge = src * k + dst
    order = np.argsort(edge, kind="stable")
    uniq, first = np.unique(edge[order], return_index=True)
    pieces = np.split(dt[order], first[1:])
    intervals = MappingProxyType({(int(e // k), int(e % k)): _readonly(p) for e, p in zip(uniq, pieces)})

    out = counts.sum(axis=1)
    transitions = np.divide(counts, out[:, None], out=np.zeros((k, k)), where=out[:, None] > 0)
    start = np.bincount([int(s[0]) for s in seqs], minlength=k) / len(seqs)
    ends = np.bincount([int(s[-1]) for s in seqs], minlength=k)
    jumps = _jumps(out > 0, start, means[:, active], dead_end)
    walk = (counts + ends[:, None] * jumps) / (out + ends)[:, None]

    return StochasticModel(
        clusters=clusters, means=_readonly(means), stds=_readonly(stds), counts=_readonly(counts),
        transitions=_readonly(transitions), ends=_readonly(ends), jumps=_readonly(jumps), walk=_readonly(walk), start=_readonly(start),
        intervals=intervals, sequences=seqs, demo_min=_readonly(demo_min), demo_max=_readonly(demo_max),
        lower=_readonly(_limits(lower, d, -np.inf, "lower")), upper=_readonly(_limits(upper, d, np.inf, "upper")),
        active=_readonly(active), vigilance=float(vigilance), gamma=float(gamma),
        dead_end=dead_end, joint_names=names)


def _jumps(live: np.ndarray, start: np.ndarray, means: np.ndarray, policy: str) -> np.ndarray:
    """``(k, k)`` per cluster, where a walk jumps at a source's end.

    ``live``: ``(k,)`` bool, clusters with learned outgoing transitions;
    ``means``: ``(k, d_active)`` rad.
    """
    k = len(live)
    restart = start * live
    restart = restart / restart.sum()  # some source has two key frames, so its start is live
    jumps = np.repeat(restart[None], k, axis=0)
    if policy == "nearest":
        dist = ((means[:, None] - means[None]) ** 2).sum(axis=2)
        dist[:, ~live] = np.inf
        np.fill_diagonal(dist, np.inf)
        for c in range(k):
            if np.isfinite(dist[c]).any():
                jumps[c] = 0.0
                jumps[c, int(np.argmin(dist[c]))] = 1.0
    return jumps


def resolve_seed(seed: int | None) -> int:
    """``seed`` itself, or for None a fresh seed from the operating system's entropy (print it to repeat)."""
    if seed is None:
        return int(np.random.SeedSequence().entropy % (2 ** 63))
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MscriptError(f"a seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _pick(cum: np.ndarray, x: float) -> int:
    """The index ``i`` with ``cum[i-1] <= x < cum[i]`` for cumulative weights ``cum`` and ``0 <= x``.

    Empty bins are never picked; an ``x`` at or past the end (rounding) picks
    the last non-empty bin.
    """
    i = int(np.searchsorted(cum, x, side="right"))
    if i >= len(cum):
        i = int(np.searchsorted(cum, cum[-1], side="left"))
    return i


def generate_motion(model: StochasticModel, duration_s: float, seed: int | None = None,
                    lower: np.ndarray | None = None, upper: np.ndarray | None = None, *,
                    start: int | None = None) -> Generated:
    """Walk the model's graph for ``duration_s`` seconds (paper 6.2).

    Args:
        model: a learned :class:`StochasticModel`.
        duration_s: seconds, ``> 0``; the last key frame is the first at or
            after it.
        seed: for ``Generator(PCG64(seed))``; None: a fresh one (in the result).
        lower, upper: ``(d,)`` joint limits, rad; default: the model's.
            Postures stay inside them and inside the demonstrated range.
        start: the first cluster; None: drawn from the start distribution
            (``model.sequences[0][0]`` is the first key frame's cluster).

    Draws, in this order: the start cluster (one uniform, unless given),
    then per step one uniform for the next cluster and one for the interval;
    then all postures as one ``(m, d)`` standard-normal block; then, for up
    to :data:`RESAMPLE_ROUNDS` rounds, a redraw of every joint value outside
    its bounds; values still outside are clipped.
    """
    duration_s = float(duration_s)
    if not (duration_s > 0 and np.isfinite(duration_s)):
        raise MscriptError(f"the duration of a generated motion must be positive, got {duration_s} s")
    seed = resolve_seed(seed)
    d, k = model.d, model.k
    lim_lo = model.lower if lower is None else _limits(lower, d, -np.inf, "lower")
    lim_hi = model.upper if upper is None else _limits(upper, d, np.inf, "upper")
    lo, hi = np.maximum(model.demo_min, lim_lo), np.minimum(model.demo_max, lim_hi)
    if np.any(lo > hi):
        j = int(np.flatnonzero(lo > hi)[0])
        name = model.joint_names[j] if model.joint_names else f"joint {j}"
        raise MscriptError(f"{name}: the demonstrated range [{model.demo_min[j]:.4f}, {model.demo_max[j]:.4f}] rad "
                           f"lies outside the joint limits [{lim_lo[j]:.4f}, {lim_hi[j]:.4f}] rad")
    if start is not None and not (0 <= int(start) < k):
        raise MscriptError(f"start cluster {start} is not one of the model's {k} clusters")

    # Intervals of all edges in one flat array, pooled list first (for jumps).
    pooled = model.all_intervals
    offset = np.zeros((k, k), dtype=np.int64)
    length = np.zeros((k, k), dtype=np.int64)
    flat = [pooled]
    at = len(pooled)
    for (i, j), v in sorted(model.intervals.items()):
        offset[i, j], length[i, j] = at, len(v)
        flat.append(v)
        at += len(v)
    flat_intervals = np.concatenate(flat)
    out = model.counts.sum(axis=1)
    cum_counts = np.cumsum(model.counts, axis=1)
    cum_jumps = np.cumsum(model.jumps, axis=1)
    total = out + model.ends
    start_cum = np.cumsum(model.start)

    rng = np.random.Generator(np.random.PCG64(seed))
    c = int(start) if start is not None else _pick(start_cum, rng.random())
    ids = [c]
    times = [0.0]
    t = 0.0
    while t < duration_s:
        u = rng.random(2)
        x = u[0] * total[c]
        if x < out[c]:  # a learned edge, with one of its intervals
            nxt = _pick(cum_counts[c], x)
            n_int = length[c, nxt]
            dt = flat_intervals[offset[c, nxt] + min(int(u[1] * n_int), n_int - 1)]
        else:  # a jump at a source's end, with any observed interval
            nxt = _pick(cum_jumps[c], (x - out[c]) / model.ends[c])
            dt = pooled[min(int(u[1] * len(pooled)), len(pooled) - 1)]
        t += float(dt)
        c = nxt
        ids.append(c)
        times.append(t)
    ids_a = np.asarray(ids, dtype=np.int64)

    mean, std = model.means[ids_a], model.stds[ids_a]
    q = mean + std * rng.standard_normal(mean.shape)
    for _ in range(RESAMPLE_ROUNDS):
        bad = (q < lo) | (q > hi)
        n_bad = int(bad.sum())
        if not n_bad:
            break
        q[bad] = mean[bad] + std[bad] * rng.standard_normal(n_bad)
    q = np.clip(q, lo, hi)
    return Generated(times=_readonly(np.asarray(times)), postures=_readonly(q),
                     cluster_ids=_readonly(ids_a), seed=seed)


def generate(model: StochasticModel, duration_s: float, seed: int | None = None,
             lower: np.ndarray | None = None, upper: np.ndarray | None = None, *,
             start: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times (m,) s, postures (m, d) rad, cluster_ids (m,))``: :func:`generate_motion` without the seed.

    Pass an int seed (from :func:`resolve_seed`) to be able to print and repeat it.
    """
    g = generate_motion(model, duration_s, seed, lower, upper, start=start)
    return g.times, g.postures, g.cluster_ids
