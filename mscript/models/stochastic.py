"""The stochastic motion model (paper sections 5.2 and 6.2).

Learning (:func:`learn`), from one or more *sources* (each a key-frame
sequence: key times and key postures of one demo or action):

1. all key postures are clustered by posture with Gaussian ART
   (:mod:`mscript.models.gaussian_art`), sources in the order given, key
   frames in time order;
2. each source's key-frame sequence is rewritten as a cluster sequence, and
   **consecutive repeats are merged**: a run of key frames in one cluster is
   one *visit* of that cluster's state, with a *dwell* (seconds from the
   run's first key frame to its last) and a *move* (the run's last key
   posture minus its first: how the posture drifts while it dwells);
3. transitions between consecutive visits (never a cluster to itself) are
   counted into a ``(k, k)`` matrix and normalised per row: the weighted
   directed graph of paper figure 11. Each edge keeps every interval
   (seconds from the last key frame of one visit to the first of the next)
   it was observed with. The start distribution counts each source's first
   cluster.

Generation (:func:`generate`, paper 6.2): a start cluster, then each next
cluster dealt from the current one's *deck* (below: every single draw
follows the outgoing transition probabilities; a motion's frequencies track
them closely) with a limit on verbatim copies of the sources (below); per visit one
observed run of that cluster is drawn and **replayed from a drawn entry
posture**: its entry is the run's demonstrated entry plus noise from the
cluster's spread, and every key frame of the run follows at the run's
offsets, entry + the run's demonstrated deltas (all kept inside the joint
limits and the demonstrated range of every joint); every interval drawn
uniformly from the intervals observed on that edge; until the requested
duration is reached. (Replaying only a run's first and last key frame left
seconds-long gaps between fast moves, and the timing stage's C2 spline
through them swung by up to 13 rad.)

**Decks: variance-reduced transition draws.** Drawing each successor
independently, a 60 s motion leaves each cluster only ~5 times, and its
transition frequencies are off the graph by a total-variation distance of
0.2-0.3 from sampling noise alone (the Bandai dance on g1). Instead each row
of :attr:`StochasticModel.walk` is a **deck**: ``L_c`` cards, ``L_c *
walk[c, j]`` of them naming ``j`` (the row's exact fractions, see
:func:`deck_weights`), laid out in the order of Balinski and Young's quota
method (:func:`quota_order`: after every ``n`` cards each ``j`` has been dealt
``floor`` or ``ceil`` of ``n * walk[c, j]`` times), **cut at a uniformly random
card** per motion and row; the walk's ``n``-th departure from ``c`` takes the
deck's ``n``-th card after the cut (cyclically). Because the cut is uniform,
every single draw, taken alone, names ``j`` with probability exactly
``walk[c, j]``, as an independent draw would. What changes is only the joint
statistics: the draws from one row are not independent (that is the point),
so the walk is not a Markov chain in the strict sense (given the draws
before, the next is not distributed as the row): any ``n`` consecutive cards
of a row name each ``j`` within 2 of ``n * walk[c, j]`` times (the window of a
sequence whose every prefix is within 1), where independent draws stray by
``sqrt(n)``. Where the verbatim limit or the clearance checks exclude the
card, the first allowed card after it is dealt instead and the two swap
places (the excluded one is dealt later); where every card is excluded, the
walk jumps (drawn from the row of :attr:`StochasticModel.jumps`) or
backtracks, and a backtracked departure's card is dealt again.

**Safety** (``clearance=``, a :class:`mscript.models.safety.Clearance`):
each visit's key postures must keep the key margin between every pair of
bodies, and the centre of mass (the validator's balance criterion,
:mod:`mscript.validate.balance`) the balance margins inside the support
polygon; the spline the timing stage will play through the key postures the
path margins; and the move from ``initial`` to the first key posture the
chord margins. The walk is drawn unchecked first (the checks rarely change
it, and one batched check of every visit costs a fraction of one check per
visit), then :func:`_repair_walk` checks it: every key posture at once; a
visit that fails is drawn again (all such visits together, up to
:data:`POSTURE_REDRAWS` draws), then the cluster's demonstrated runs are
tried noise-free. Then the spline: where an interval comes closer than the
path margins and the straight move (the chord) between its key postures
keeps the chord margins, the chord's midpoint becomes a key frame, which
pulls the spline onto the chord (:data:`PATH_ROUNDS` rounds); where the chord
does not, the visit after it is drawn again with its moves checked (else
the visit before it), up to :data:`PATH_REDRAW_ROUNDS` rounds. Where no
redraw makes a visit clear, its cluster is excluded at that step and the
walk goes on from the visit before it, drawn unchecked and checked again
(backtracking as for the verbatim limit where every way on is excluded).
Every draw still comes from the one seeded generator.

**Posture features and scale.** Gaussian ART sees the joints that *shape*
the motion, each in units of its own demonstrated spread: a joint's spread
``s_i`` is the standard deviation of its key-frame values over all sources;
the feature joints are those with ``s_i >= FEATURE_FRACTION * max s``
(breathing, a few degrees of head or waist: not features; they are still
generated, from each cluster's members); a feature is ``(q_i - mean_i) / s_i``.
``gamma`` is thus the initial standard deviation of a new cluster in
spreads, and ``sigma_min`` (default ``SIGMA_FLOOR * gamma``) floors every
learned one, so a cluster never narrows to a single posture and keeps
accepting postures within ``sigma_min * sqrt(-2 ln vigilance)`` spreads (RMS
over the features). The match is the per-joint geometric mean (see
:mod:`~mscript.models.gaussian_art`), so the vigilance means the same on
every robot and every motion: ``0.75`` accepts a posture whose RMS z-score
over the feature joints is at most 0.76. The defaults (``DEFAULT_GAMMA =
2.5`` spreads, ``SIGMA_FLOOR = 0.5``, ``DEFAULT_VIGILANCE = 0.75``) come from
``bench/bench_stochastic.py`` and the stdlib scripts on the four robots.

**Generation distribution.** The ART Gaussian (floored, in spreads) decides
membership; a key posture is drawn from the cluster's *members*: mean and
standard deviation of the key postures it learned, per joint, in radians
(:attr:`StochasticModel.means`, :attr:`StochasticModel.stds`).

**Verbatim limit.** A first-order walk on a graph with few branches copies
the source. ``max_verbatim`` (default 5) bounds the longest run of the
generated *merged* cluster sequence that occurs, in order, in a source's
merged sequence: a next cluster that would make it longer is excluded from
that step's draw (the first allowed card is dealt instead, see decks); if every learned edge is
excluded the walk jumps (as at a source end); if that is excluded too, it backtracks (at most
:data:`MAX_BACKTRACKS` times per motion; after that, at every corner one step may copy past the
limit, the clearance checks staying).

**Source ends and dead ends.** A source's last visit has no successor:
the source *ended* there. Each end is counted as an observation like a
transition (``ends[c]`` per cluster), and where it was observed the walk may
*jump*: from cluster ``c`` it follows a learned edge with probability
``out_c / (out_c + ends_c)`` and jumps with probability
``ends_c / (out_c + ends_c)`` (``out_c`` = learned transitions leaving ``c``).
A *dead end* (a cluster with no outgoing transition) therefore always
jumps. Where to:

* ``dead_end="restart"`` (the default): to the start distribution restricted
  to clusters with outgoing transitions, other than ``c`` itself when
  another exists (the dance begins again).
* ``dead_end="nearest"``: to the cluster with the closest mean posture (RMS
  joint angle) among the other clusters with outgoing transitions (none:
  as "restart").

A jump's interval is drawn from all intervals observed in the sources.
:attr:`StochasticModel.walk` is the transition matrix generation samples
(before the verbatim limit): ``(counts + ends * jumps) / (out + ends)`` per
row; it equals :attr:`StochasticModel.transitions` on every row without an end.

**Seeds.** Every random draw comes from ``numpy.random.Generator(PCG64(seed))``;
the same model, seed, duration and limits give the same arrays bit for bit.
``seed=None`` means a fresh seed from the operating system:
:func:`resolve_seed` turns it into an int the caller can print and pass
again to repeat a motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from mscript.errors import MscriptError
from mscript.models.gaussian_art import Clusters, GaussianART

__all__ = [
    "StochasticModel", "Generated", "learn", "generate", "generate_motion", "resolve_seed", "merge_repeats",
    "verbatim_run", "deck_weights", "quota_order", "DEFAULT_VIGILANCE", "DEFAULT_GAMMA", "DEFAULT_MAX_VERBATIM",
    "DEAD_END_POLICIES",
]

#: Default Gaussian ART vigilance (scripts may set their own), per-joint geometric-mean match.
DEFAULT_VIGILANCE = 0.75
#: Default initial standard deviation of a new cluster, in spreads (per joint).
DEFAULT_GAMMA = 2.5
#: Default floor on learned standard deviations, as a fraction of gamma.
SIGMA_FLOOR = 0.5
#: Feature joints: spread at least this fraction of the largest spread.
FEATURE_FRACTION = 0.2
#: Default bound on verbatim copies of a source's merged cluster sequence.
DEFAULT_MAX_VERBATIM = 5
#: Where a walk jumps at a source's end (and so from a dead end); the first is the default.
DEAD_END_POLICIES = ("restart", "nearest")
#: Joints whose demonstrated range is at most this (rad) are constant.
CONSTANT_RANGE = 1e-9
#: Most backtracking steps of one generation; where the search runs out at a corner, one step may copy
#: past the verbatim limit (the clearance checks stay) and a tenth as many more backtracks remain; where
#: even that collides, postures are accepted unchecked.
MAX_BACKTRACKS = 1000
#: Generated entry posture = a demonstrated entry + this fraction of the cluster's std times N(0, 1).
NOISE_FRACTION = 0.3
#: rad: generated key postures stay this far inside the joint limits (when the demonstrated range allows).
LIMIT_MARGIN = 0.01
#: Quantile of the demonstrated joint speeds between key frames that bounds a generated move.
SPEED_QUANTILE = 0.9
#: Most cards in a row's deck (see :func:`deck_weights`).
MAX_DECK = 4096
#: Redraws of an out-of-range joint value before it is clipped.
RESAMPLE_ROUNDS = 8
#: With a clearance check: draws of a visit's entry before the cluster's demonstrated runs are tried.
POSTURE_REDRAWS = 6
#: With a clearance check: rounds of key frames inserted where the timed spline comes too close.
PATH_ROUNDS = 6
#: Key intervals on either side of an inserted key frame checked again in the next round.
PATH_RECHECK = 3
#: With a clearance check: rounds of redraws where the spline through an unchecked walk comes too close.
PATH_REDRAW_ROUNDS = 4
#: With a clearance check: most times a motion is cut back and walked on where inserted key frames did not
#: make the spline clear.
MAX_RESTARTS = 20


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def merge_repeats(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(states, first, last)``: ``labels`` with consecutive repeats merged, and each run's
    first and last index in ``labels``.

    >>> [a.tolist() for a in merge_repeats(np.array([0, 0, 1, 1, 1, 0, 2]))]
    [[0, 1, 0, 2], [0, 2, 5, 6], [1, 4, 5, 6]]
    """
    labels = np.asarray(labels)
    if len(labels) == 0:
        e = np.zeros(0, dtype=np.int64)
        return labels.copy(), e, e
    first = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    last = np.r_[first[1:] - 1, len(labels) - 1]
    return labels[first], first, last


def verbatim_run(generated: np.ndarray, sources: Sequence[np.ndarray]) -> int:
    """The longest run of consecutive entries of ``generated`` that occurs, in order, in one of
    ``sources`` (longest common substring), e.g. on merged cluster sequences."""
    best = 0
    generated = np.asarray(generated)
    for src in sources:
        src = np.asarray(src)
        prev = np.zeros(len(src) + 1, dtype=np.int64)
        for x in generated:
            cur = np.zeros_like(prev)
            cur[1:] = np.where(src == x, prev[:-1] + 1, 0)
            best = max(best, int(cur.max()))
            prev = cur
    return best


@dataclass(frozen=True, eq=False)
class StochasticModel:
    """A learned stochastic motion model. Arrays are read-only.

    ``k`` clusters, ``d`` joints, ``n`` key frames over all sources.

    Attributes:
        clusters: the Gaussian ART result over the feature joints, in spreads
            (``(q - center) / scale``); ``labels`` ``(n,)`` over all key
            frames, sources concatenated.
        means: ``(k, d)`` rad, the mean of each cluster's member key postures.
        stds: ``(k, d)`` rad, their standard deviation (a one-member cluster: 0).
        counts: ``(k, k)`` int, transitions observed between consecutive
            visits (merged repeats), from cluster ``i`` to ``j != i``.
        transitions: ``(k, k)`` learned probabilities ``counts / row sums``;
            a dead end's row is all zeros; the diagonal is 0.
        ends: ``(k,)`` int, sources whose last visit lies in each cluster.
        jumps: ``(k, k)`` where the walk jumps to from each cluster at a
            source end (the dead-end policy); rows sum to 1.
        walk: ``(k, k)`` what generation samples,
            ``(counts + ends[:, None] * jumps) / (out + ends)[:, None]``; rows sum to 1.
        start: ``(k,)`` probability that a source starts in each cluster.
        intervals: ``(i, j)`` -> ``(m,)`` seconds from the last key frame of a
            visit of ``i`` to the first of the next visit, of ``j``, in the order seen.
        dwells: ``c`` -> ``(r,)`` seconds, the dwell of every observed visit of
            ``c`` (0: a single key frame), in order.
        moves: ``c`` -> ``(r, d)`` rad, each visit's last minus first key posture.
        entries: ``c`` -> ``(r, d)`` rad, each visit's first key posture.
        runs: ``c`` -> per observed visit ``(offsets (n,) s, deltas (n, d) rad)``: every key
            frame of the visit, seconds after its first and posture minus its first
            (``offsets[0] == 0``, ``deltas[0] == 0``; ``offsets[-1]`` is the dwell,
            ``deltas[-1]`` the move). Generation replays them from the drawn entry.
        sequences: per source, ``(v_i,)`` int, its merged cluster sequence (one entry per visit).
        keyframe_sequences: per source, ``(k_i,)`` int, the cluster of every key frame.
        demo_min, demo_max: ``(d,)`` rad, the demonstrated range of every joint.
        lower, upper: ``(d,)`` rad, the joint limits given to :func:`learn`
            (``-inf`` / ``inf`` when not given).
        active: ``(d,)`` bool, the joints that move.
        features: ``(d,)`` bool, the joints Gaussian ART clusters on.
        center, scale: ``(d,)`` rad, feature ``= (q - center) / scale`` (scale: each joint's spread).
        speed: ``(d,)`` rad/s, each joint's demonstrated speed between key frames
            (:data:`SPEED_QUANTILE` of ``|dq| / dt``; inf for a constant joint).
        vigilance, gamma, sigma_min: the Gaussian ART settings (gamma, sigma_min in spreads).
        dead_end: the dead-end policy, one of :data:`DEAD_END_POLICIES`.
        joint_names: ``(d,)`` names, when the sources had them, else ``()``.
        decks: per cluster, ``(L_c,)`` int, its row of ``walk`` as a deck of cards (successor
            clusters, ``L_c * walk[c, j]`` cards of ``j``) in the order they are dealt
            (:func:`quota_order`); generation cuts each at a random card (module docs: decks).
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
    dwells: Mapping[int, np.ndarray]
    moves: Mapping[int, np.ndarray]
    entries: Mapping[int, np.ndarray]
    runs: Mapping[int, tuple[tuple[np.ndarray, np.ndarray], ...]]
    sequences: tuple[np.ndarray, ...]
    keyframe_sequences: tuple[np.ndarray, ...]
    demo_min: np.ndarray
    demo_max: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    active: np.ndarray
    features: np.ndarray
    center: np.ndarray
    scale: np.ndarray
    speed: np.ndarray
    vigilance: float
    gamma: float
    sigma_min: float
    dead_end: str
    joint_names: tuple[str, ...] = ()
    decks: tuple[np.ndarray, ...] = ()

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
    def visits(self) -> np.ndarray:
        """``(k,)`` int, visits (runs of key frames) per cluster."""
        return np.bincount(np.concatenate(self.sequences), minlength=self.k)

    @property
    def dead_ends(self) -> np.ndarray:
        """``(m,)`` int, the clusters with no outgoing transition."""
        return np.flatnonzero(self.counts.sum(axis=1) == 0)

    @property
    def all_intervals(self) -> np.ndarray:
        """Every observed interval between visits, seconds (edges in row-major order)."""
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
            ``times[-1] >= duration`` (the last visit is the first to reach it;
            its entry and, when it dwells, its exit key frame).
        postures: ``(m, d)`` rad, key postures.
        cluster_ids: ``(m,)`` int, the cluster each key posture was drawn from
            (a visit with a dwell gives two key frames of its cluster).
        visits: ``(v,)`` int, the merged cluster sequence (one entry per visit).
        seed: the seed used (an int, also when a fresh one was chosen).
        stats: what the clearance check did: ``redraws`` (entry postures drawn again),
            ``fallbacks`` (demonstrated runs used), ``bans`` (clusters excluded at a step),
            ``backtracks``, ``inserted`` (key frames added on the spline), ``unsafe``
            (1 when the search gave up and accepted unchecked postures; 1 more when the
            spline still came too close after :data:`PATH_ROUNDS` rounds of inserted key frames),
            ``verbatim_skips`` (steps that copied past the verbatim limit because no way on kept it:
            after :data:`MAX_BACKTRACKS` backtracks, every such corner takes one step past it).
    """

    times: np.ndarray
    postures: np.ndarray
    cluster_ids: np.ndarray
    visits: np.ndarray
    seed: int
    stats: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))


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
          gamma: float = DEFAULT_GAMMA, sigma_min: float | None = None,
          lower: np.ndarray | None = None, upper: np.ndarray | None = None,
          dead_end: str = "restart", joint_names: Sequence[str] | None = None) -> StochasticModel:
    """Learn a stochastic motion model from key-frame sequences.

    Args:
        sequences: the sources, each ``(key_times (k_i,) s, key_postures (k_i, d) rad)``
            or an object with ``times``, ``q`` (and optionally ``joint_names``),
            such as a ``KeyframeMotion``; all with the same ``d``.
        vigilance: Gaussian ART vigilance in ``(0, 1]`` (per-joint geometric
            mean of the match); higher, more clusters.
        gamma: initial standard deviation of a new cluster, in spreads
            (each feature joint's standard deviation over the key frames).
        sigma_min: floor on learned standard deviations, in spreads
            (``<= gamma``); None: ``SIGMA_FLOOR * gamma``.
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
    if sigma_min is None and np.isfinite(gamma) and gamma > 0:
        sigma_min = SIGMA_FLOOR * float(gamma)
    art = GaussianART(vigilance=vigilance, gamma=gamma, sigma_min=sigma_min or 0.0)  # validates settings

    q_all = np.concatenate([q for _, q, _ in sources])
    n = len(q_all)
    demo_min, demo_max = q_all.min(axis=0), q_all.max(axis=0)
    active = (demo_max - demo_min) > CONSTANT_RANGE
    center = q_all.mean(axis=0)
    spread = q_all.std(axis=0)
    features = active & (spread >= FEATURE_FRACTION * spread.max()) if active.any() else active
    scale = np.where(features, spread, 1.0)
    if features.any():
        clusters = art.fit((q_all[:, features] - center[features]) / scale[features])
    else:  # nothing moves: one cluster holds every key frame
        clusters = Clusters(_readonly(np.zeros((1, 0))), _readonly(np.zeros((1, 0))),
                            _readonly(np.array([n])), _readonly(np.zeros(n, dtype=np.int64)))
    k = clusters.k
    labels = clusters.labels

    # The generation Gaussians: members' mean and standard deviation, per joint, rad.
    pop = np.bincount(labels, minlength=k).astype(float)
    sums = np.zeros((k, d))
    np.add.at(sums, labels, q_all)
    means = sums / pop[:, None]
    sq = np.zeros((k, d))
    np.add.at(sq, labels, (q_all - means[labels]) ** 2)
    stds = np.sqrt(sq / pop[:, None])
    means[:, ~active] = demo_min[~active]
    stds[:, ~active] = 0.0

    # Each source as a merged cluster sequence: visits, dwells, moves; transitions and intervals.
    bounds = np.cumsum([0] + [len(t) for t, _, _ in sources])
    key_seqs, seqs = [], []
    src_l, dst_l, dt_l = [], [], []
    dwell_l: list[list[float]] = [[] for _ in range(k)]
    move_l: list[list[np.ndarray]] = [[] for _ in range(k)]
    entry_l: list[list[np.ndarray]] = [[] for _ in range(k)]
    run_l: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(k)]
    for (times, q, _), a, b in zip(sources, bounds[:-1], bounds[1:]):
        lab = labels[a:b]
        key_seqs.append(_readonly(lab))
        states, first, last = merge_repeats(lab)
        seqs.append(_readonly(states))
        for c, f, l in zip(states, first, last):
            dwell_l[int(c)].append(float(times[l] - times[f]))
            move_l[int(c)].append(q[l] - q[f])
            entry_l[int(c)].append(q[f])
            run_l[int(c)].append((_readonly(times[f:l + 1] - times[f]), _readonly(q[f:l + 1] - q[f])))
        src_l.append(states[:-1])
        dst_l.append(states[1:])
        dt_l.append(times[first[1:]] - times[last[:-1]])
    src = np.concatenate(src_l).astype(np.int64)
    dst = np.concatenate(dst_l).astype(np.int64)
    dt = np.concatenate(dt_l)
    counts = np.zeros((k, k), dtype=np.int64)
    np.add.at(counts, (src, dst), 1)
    edge = src * k + dst
    order = np.argsort(edge, kind="stable")
    uniq, first_e = np.unique(edge[order], return_index=True)
    pieces = np.split(dt[order], first_e[1:]) if len(edge) else []
    intervals = MappingProxyType({(int(e // k), int(e % k)): _readonly(p) for e, p in zip(uniq, pieces)})
    dwells = MappingProxyType({c: _readonly(np.asarray(dwell_l[c])) for c in range(k)})
    moves = MappingProxyType({c: _readonly(np.asarray(move_l[c]).reshape(-1, d)) for c in range(k)})
    entries = MappingProxyType({c: _readonly(np.asarray(entry_l[c]).reshape(-1, d)) for c in range(k)})
    runs = MappingProxyType({c: tuple(run_l[c]) for c in range(k)})

    vel = [np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None] for t, q, _ in sources if len(t) > 1]
    speed = np.quantile(np.concatenate(vel), SPEED_QUANTILE, axis=0)
    speed = np.where(active & (speed > 0), speed, np.inf)

    out = counts.sum(axis=1)
    transitions = np.divide(counts, out[:, None], out=np.zeros((k, k)), where=out[:, None] > 0)
    start = np.bincount([int(s[0]) for s in seqs], minlength=k) / len(seqs)
    ends = np.bincount([int(s[-1]) for s in seqs], minlength=k)
    if out.sum() == 0:  # every source stays in one cluster: a pose held; nothing to walk
        raise MscriptError("the sources' key frames all fall into one posture cluster: no transition to learn",
                           hint="raise the vigilance, or learn from a motion with more than one posture")
    jumps = _jumps(out > 0, start, means[:, active], dead_end, transitions)
    walk = (counts + ends[:, None] * jumps) / (out + ends)[:, None]

    return StochasticModel(
        clusters=clusters, means=_readonly(means), stds=_readonly(stds), counts=_readonly(counts),
        transitions=_readonly(transitions), ends=_readonly(ends), jumps=_readonly(jumps), walk=_readonly(walk),
        start=_readonly(start), intervals=intervals, dwells=dwells, moves=moves, entries=entries, runs=runs, sequences=tuple(seqs),
        keyframe_sequences=tuple(key_seqs), demo_min=_readonly(demo_min), demo_max=_readonly(demo_max),
        lower=_readonly(_limits(lower, d, -np.inf, "lower")), upper=_readonly(_limits(upper, d, np.inf, "upper")),
        active=_readonly(active), features=_readonly(features), center=_readonly(center),
        scale=_readonly(scale), speed=_readonly(speed), vigilance=float(vigilance), gamma=float(gamma), sigma_min=float(art.sigma_min),
        dead_end=dead_end, joint_names=names,
        decks=tuple(_readonly(quota_order(deck_weights(row))) for row in walk))


def _jumps(live: np.ndarray, start: np.ndarray, means: np.ndarray, policy: str,
           transitions: np.ndarray) -> np.ndarray:
    """``(k, k)`` per cluster, where a walk jumps at a source's end.

    ``live``: ``(k,)`` bool, clusters with learned outgoing transitions;
    ``means``: ``(k, d_active)`` rad.
    """
    k = len(live)
    restart = start * live
    if restart.sum() == 0:  # no source starts in a live cluster: any live cluster
        restart = live.astype(float)
    jumps = np.repeat(restart[None], k, axis=0)
    for c in range(k):  # not back into the cluster it leaves: without another start, where c leads
        row = jumps[c].copy()
        row[c] = 0.0
        if row.sum() == 0:
            row = transitions[c].copy() if live[c] else live * (np.arange(k) != c)
        if row.sum() > 0:
            jumps[c] = row
    jumps /= jumps.sum(axis=1, keepdims=True)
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


def deck_weights(p: np.ndarray) -> np.ndarray:
    """``(k,)`` int card counts ``W`` with ``W / W.sum() == p``: a row of the walk as a deck.

    The rows are ratios of observation counts (transitions, source ends, start counts), so each
    entry is recovered as a fraction with denominator at most :data:`MAX_DECK` and the deck has
    their least common multiple of cards. A row that is no such fraction (not from :func:`learn`)
    gets ``MAX_DECK`` cards by largest remainders (each probability then off by under ``1 / MAX_DECK``).

    >>> deck_weights(np.array([0.5, 0.25, 0.25, 0.0])).tolist()
    [2, 1, 1, 0]
    """
    p = np.asarray(p, dtype=float)
    if p.ndim != 1 or not np.all(np.isfinite(p)) or np.any(p < 0) or not p.sum() > 0:
        raise MscriptError(f"a deck needs non-negative finite probabilities with a positive sum, got {p}")
    fr = [Fraction(float(x)).limit_denominator(MAX_DECK) for x in p]
    size = 1
    for f in fr:
        size = math.lcm(size, f.denominator)
    if size <= MAX_DECK and all(abs(float(f) - x) <= 1e-12 for f, x in zip(fr, p)) and sum(fr) == 1:
        return np.array([int(f * size) for f in fr], dtype=np.int64)
    x = p / p.sum() * MAX_DECK
    w = np.floor(x).astype(np.int64)
    w[np.argsort(-(x - w), kind="stable")[:MAX_DECK - int(w.sum())]] += 1
    return w


def quota_order(weights: np.ndarray) -> np.ndarray:
    """``(L,)`` int, ``L = weights.sum()``: the order a deck with ``weights[j]`` cards of each ``j`` is
    dealt in, such that after every prefix of ``n`` cards each ``j`` has been dealt ``floor(n p_j)`` or
    ``ceil(n p_j)`` times (``p = weights / L``): Balinski and Young's quota method (1975), which
    gives the next card to the ``j`` with the largest ``weights[j] / (dealt_j + 1)`` among those still
    under their upper quota ``dealt_j < (n + 1) p_j``.

    >>> quota_order(np.array([2, 1, 1])).tolist()
    [0, 1, 0, 2]
    """
    w = np.asarray(weights, dtype=np.int64)
    size = int(w.sum())
    dealt = np.zeros(len(w), dtype=np.int64)
    out = np.empty(size, dtype=np.int64)
    for n in range(size):
        priority = np.where(dealt * size < (n + 1) * w, w / (dealt + 1.0), -1.0)
        j = int(np.argmax(priority))
        out[n] = j
        dealt[j] += 1
    return out

def generate_motion(model: StochasticModel, duration_s: float, seed: int | None = None,
                    lower: np.ndarray | None = None, upper: np.ndarray | None = None, *,
                    start: int | None = None, max_verbatim: int | None = DEFAULT_MAX_VERBATIM,
                    clearance: Any = None, initial: np.ndarray | None = None) -> Generated:
    """Walk the model's graph for ``duration_s`` seconds (paper 6.2).

    Args:
        model: a learned :class:`StochasticModel`.
        duration_s: seconds, ``> 0``; the last visit is the first to reach it.
        seed: for ``Generator(PCG64(seed))``; None: a fresh one (in the result).
        lower, upper: ``(d,)`` joint limits, rad; default: the model's.
            Postures stay inside them and inside the demonstrated range.
        start: the first cluster; None: drawn from the start distribution.
        max_verbatim: the longest run of the merged cluster sequence allowed
            to copy a source's (see the module docs); None: no limit.
        clearance: a :class:`mscript.models.safety.Clearance` for the robot
            (postures are its ``(n_joints,)`` vectors), or None: no collision
            or balance checks. With it, every key posture keeps the key margins
            (pairs of bodies, and the centre of mass inside the support polygon)
            and the spline the timing stage plays through them the path margins
            (see the module docs: the walk drawn first and checked at once, redraws,
            demonstrated fallbacks, inserted key frames, bans).
        initial: ``(d,)`` rad, where the robot is before the motion (the move
            from it to the first key posture is checked too); None: not checked.

    Draws, in this order: the cut of every row's deck (``k`` uniforms), the
    start cluster (one uniform, unless given) and its visit's run (one
    uniform), then that visit's entry noise; then per step two uniforms (the
    interval, the run of the next visit; the next cluster is the row's next
    card, one more uniform only for a jump when every card is excluded) and
    the next visit's entry noise: a ``(d,)`` standard-normal vector,
    then for up to :data:`RESAMPLE_ROUNDS` rounds a redraw of every value
    outside its bounds (the rest clipped). With a clearance, the redraws
    follow the whole walk (:func:`_repair_walk`: in rounds, the visits of a
    round in order), each drawing entry noise in the same way; where a visit is
    excluded, the walk goes on from the visit before it with the next uniforms.
    """
    duration_s = float(duration_s)
    if not (duration_s > 0 and np.isfinite(duration_s)):
        raise MscriptError(f"the duration of a generated motion must be positive, got {duration_s} s")
    if max_verbatim is not None and int(max_verbatim) < 1:
        raise MscriptError(f"max_verbatim must be at least 1 (or None), got {max_verbatim}")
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
    # Keep LIMIT_MARGIN inside the joint limits (where the range allows): the timing stage's curve
    # through the key postures needs a little room.
    lo = np.where(lim_lo + LIMIT_MARGIN <= hi, np.maximum(lo, lim_lo + LIMIT_MARGIN), lo)
    hi = np.where(lim_hi - LIMIT_MARGIN >= lo, np.minimum(hi, lim_hi - LIMIT_MARGIN), hi)

    pooled = model.all_intervals
    if len(pooled) == 0:
        pooled = np.array([float(np.median(np.concatenate([model.dwells[c] for c in range(k)]))) or 0.5])
    n_runs = np.array([len(model.dwells[c]) for c in range(k)])
    # The sources' merged sequences, one array with -1 between sources, for the verbatim limit.
    src = np.concatenate([np.r_[s, -1] for s in model.sequences]).astype(np.int64)
    limit = None if max_verbatim is None else int(max_verbatim)
    rng = np.random.Generator(np.random.PCG64(seed))
    # One deck per row of the walk (module docs: decks), cut at a random card; departures[c]: cards
    # dealt from row c so far (the walk's departures from c).
    decks = [np.array(dk) for dk in (model.decks or tuple(quota_order(deck_weights(r)) for r in model.walk))]
    cut = [min(int(x * len(dk)), len(dk) - 1) for x, dk in zip(rng.random(k), decks)]
    departures = np.zeros(k, dtype=np.int64)

    def deal(c: int, banned: np.ndarray | None) -> int | None:
        """The next card of row ``c``'s deck; where it is ``banned``, the first allowed card after it
        (the two swap places: the banned one is dealt later); None when no card is allowed."""
        dk = decks[c]
        at = int((cut[c] + departures[c]) % len(dk))
        if banned is None or not banned[dk[at]]:
            return int(dk[at])
        order = (at + np.arange(len(dk))) % len(dk)
        ok = ~banned[dk[order]]
        if not ok.any():
            return None
        i = int(order[int(np.argmax(ok))])
        dk[at], dk[i] = dk[i], dk[at]
        return int(dk[at])
    stats = {"redraws": 0, "fallbacks": 0, "bans": 0, "backtracks": 0, "inserted": 0, "unsafe": 0,
             "verbatim_skips": 0}
    forced = [False]  # once the search is exhausted, postures are accepted unchecked

    def draw_entry(c: int, r: int) -> np.ndarray:
        mean = model.entries[c][r]
        std = NOISE_FRACTION * model.stds[c]
        q = mean + std * rng.standard_normal(d)
        for _ in range(RESAMPLE_ROUNDS):
            bad = (q < lo) | (q > hi)
            n_bad = int(bad.sum())
            if not n_bad:
                break
            q[bad] = mean[bad] + std[bad] * rng.standard_normal(n_bad)
        return np.clip(q, lo, hi)

    def keys_of(c: int, r: int, entry: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        offsets, deltas = model.runs[c][r]
        q = np.clip(entry[None, :] + deltas, lo, hi)
        q[0] = entry
        return np.asarray(offsets, float), q

    def place(c: int, r: int) -> tuple:
        """``(run, offsets, key postures, None)``: a visit of ``c`` from the run ``r``, drawn unchecked (the
        clearance checks come after the walk, :func:`_repair_walk`)."""
        off, q = keys_of(c, r, draw_entry(c, r))
        return r, off, q, None

    init = None
    if clearance is not None and initial is not None:
        init = (np.asarray(initial, float),) + clearance.measure(initial)

    visits: list[int] = []
    placements: list = []            # per visit: (run, offsets, key postures, KeyCheck or None)
    begins: list[float] = []         # time of each visit's first key frame
    ends_at: list[float] = []        # time of each visit's last key frame
    matches: list = []               # per visit: length of the copied run ending at each source position
    bans: list = []                  # per visit: successors excluded by backtracking or clearance
    drawn: list[float] = []          # per visit: the interval drawn before it (before the speed bound)
    walk = {"backtracks": 0, "budget": MAX_BACKTRACKS, "skip_limit": False}

    def begin(start_bans: np.ndarray) -> None:
        """The first visit: from the start distribution, without the clusters ``start_bans`` (``(k,)`` bool)
        excludes (no clear first visit was found there)."""
        if start is not None:
            c = int(start)
        else:
            p0 = model.start * ~start_bans
            if p0.sum() == 0:
                p0 = np.where(~start_bans, 1.0, 0.0)
            if p0.sum() == 0:  # every cluster excluded: anything allowed, unchecked
                forced[0] = True
                p0 = model.start
            c = _pick(np.cumsum(p0 / p0.sum()), rng.random())
        placed = place(c, min(int(rng.random() * n_runs[c]), n_runs[c] - 1))
        visits[:], placements[:], begins[:], ends_at[:] = [c], [placed], [0.0], [float(placed[1][-1])]
        matches[:], bans[:], drawn[:] = [(src == c).astype(np.int64)], [np.zeros(k, dtype=bool)], [0.0]

    def pop() -> int:
        """Undo the last visit (its departure's card is dealt again, or its stand-in); its cluster."""
        bad = visits.pop()
        departures[visits[-1]] -= 1
        for stack in (placements, begins, ends_at, matches, bans, drawn):
            stack.pop()
        return bad

    def extend() -> None:
        """Walk on from the last visit until the duration is reached."""
        while ends_at[-1] < duration_s:
            u = rng.random(2)
            c = visits[-1]
            banned = bans[-1].copy()
            if limit is not None and not walk["skip_limit"]:
                cand = np.r_[0, matches[-1][:-1]] + 1
                ext = np.zeros(k, dtype=np.int64)  # the copied run's length if the next visit were j
                np.maximum.at(ext, src[src >= 0], cand[src >= 0])
                banned |= ext > limit
            nxt = deal(c, banned if banned.any() else None)
            if nxt is None:  # every card of the row is excluded: jump instead
                p = model.jumps[c] * ~banned
                if p.sum() > 0:
                    nxt = _pick(np.cumsum(p / p.sum()), rng.random())
                elif len(visits) > 1 and walk["backtracks"] < walk["budget"]:
                    # A corner: every way on copies the source or collides. Undo the last visit,
                    # exclude it, redraw.
                    walk["backtracks"] += 1
                    bad = pop()
                    bans[-1] = bans[-1].copy()
                    bans[-1][bad] = True
                    continue
                elif limit is not None and not walk["skip_limit"]:
                    # Out of backtracks under the verbatim limit: the graph does not allow it here. This
                    # one step may copy past it (the clearance checks stay); this step's exclusions are
                    # forgotten.
                    walk["skip_limit"] = True
                    if not stats["verbatim_skips"]:  # the graph is that tight: search less from now on
                        walk["budget"] = walk["backtracks"] + MAX_BACKTRACKS // 10
                    stats["verbatim_skips"] += 1
                    bans[-1] = np.zeros(k, dtype=bool)
                    continue
                else:  # out of backtracks with every way on colliding: anything allowed, unchecked
                    nxt = deal(c, None)
                    if clearance is not None:
                        forced[0] = True
            edge = model.intervals.get((c, nxt))
            ivals = edge if edge is not None else pooled
            gap = float(ivals[min(int(u[0] * len(ivals)), len(ivals) - 1)])
            run = min(int(u[1] * n_runs[nxt]), n_runs[nxt] - 1)
            prev = placements[-1]
            placed = place(nxt, run)
            departures[c] += 1
            walk["skip_limit"] = False
            visits.append(nxt)
            placements.append(placed)
            drawn.append(gap)
            # An interval is at least what the move between the two postures takes at the demonstrated speed.
            gap = max(gap, float(np.max(np.abs(placed[2][0] - prev[2][-1]) / model.speed)))
            begins.append(ends_at[-1] + gap)
            ends_at.append(begins[-1] + float(placed[1][-1]))
            matches.append(np.where(src == nxt, np.r_[0, matches[-1][:-1]] + 1, 0) if limit is not None
                           else matches[-1])
            bans.append(np.zeros(k, dtype=bool))

    start_bans = np.zeros(k, dtype=bool)
    begin(start_bans)
    extend()

    def exclude(v: int) -> None:
        """Exclude visit ``v``'s cluster at its step and walk on from before it (``v == 0``: another start)."""
        stats["bans"] += 1
        if v == 0:
            start_bans[visits[0]] = True
            begin(start_bans)
        else:
            while len(visits) > v + 1:
                pop()
            bad = pop()
            bans[-1] = bans[-1].copy()
            bans[-1][bad] = True
        extend()

    def assemble() -> tuple:
        times, q, sizes = _walk_keys(begins, placements)
        return (times, q, np.repeat(np.asarray(visits, dtype=np.int64), sizes),
                np.repeat(np.arange(len(visits)), sizes), np.r_[0, np.cumsum(sizes)[:-1]])

    done = clearance is None or forced[0]
    settled, path_from, pending, restarts = 0, 0, [], 0
    while not done and not forced[0]:
        # Check and repair the visits from ``settled`` on (the spline from ``path_from``'s on).
        v, todo, path_from = _repair_walk(model, clearance, init, visits, placements, begins, ends_at, drawn,
                                          keys_of, draw_entry, lo, hi, n_runs, stats, settled, path_from)
        pending.append(todo)
        if v == 0 and start is not None:  # the given start has no clear first visit: accepted unchecked
            forced[0] = True
        elif v is not None:  # no repair made visit v clear: exclude its cluster there, walk on from before it
            exclude(v)
            settled, path_from = (v, v) if v > 0 else (0, 0)
            if v == 0:
                pending = []
            continue
        elif ends_at[-1] < duration_s:  # the repairs shortened the motion: walk on
            settled = path_from = len(visits)
            extend()
            continue
        if forced[0]:
            break
        n_keys = sum(len(pl[1]) for pl in placements)
        while len(visits) > 1 and ends_at[-2] >= duration_s:  # the repairs lengthened it: the last is not needed
            pop()
        if sum(len(pl[1]) for pl in placements) < n_keys:  # the spline's end moved: its last intervals again
            n_keys = sum(len(pl[1]) for pl in placements)
            pending.append(np.arange(max(n_keys - PATH_RECHECK - 2, 0), n_keys - 1))
        # The intervals left: midpoints of their (clear) chords become key frames.
        times, q, ids, own, first = assemble()
        times, q, ids, own, left = _insert_midpoints(clearance, times, q, ids, own, _key_checks(clearance, placements),
                                                     np.concatenate(pending), stats)
        if not len(left):
            done = True
        elif restarts >= MAX_RESTARTS:
            stats["unsafe"] += 1
            done = True
        else:  # where that does not work either: exclude the visit after the interval, as above
            restarts += 1
            v = int(own[left[0] + 1])
            pending = [p[p + 1 < first[v]] for p in pending] if v > 0 else []
            exclude(v)
            settled, path_from = (v, v) if v > 0 else (0, 0)
    if forced[0] and ends_at[-1] < duration_s:  # the search gave up before the duration: the rest unchecked
        extend()
    stats["backtracks"] = walk["backtracks"]
    stats["unsafe"] += int(forced[0])
    if clearance is None or forced[0]:
        times, q, ids, own, _ = assemble()
        if clearance is not None:  # accepted unchecked: the spline's key frames still where they help
            times, q, ids, own, left = _insert_midpoints(clearance, times, q, ids, own,
                                                         _key_checks(clearance, placements), None, stats)
            stats["unsafe"] += int(len(left) > 0)
    v = np.asarray(visits, dtype=np.int64)
    return Generated(times=_readonly(times), postures=_readonly(q), cluster_ids=_readonly(ids),
                     visits=_readonly(v), seed=seed, stats=MappingProxyType(stats))



def generate(model: StochasticModel, duration_s: float, seed: int | None = None,
             lower: np.ndarray | None = None, upper: np.ndarray | None = None, *,
             start: int | None = None,
             max_verbatim: int | None = DEFAULT_MAX_VERBATIM) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times (m,) s, postures (m, d) rad, cluster_ids (m,))``: :func:`generate_motion` without the seed.

    Pass an int seed (from :func:`resolve_seed`) to be able to print and repeat it.
    """
    g = generate_motion(model, duration_s, seed, lower, upper, start=start, max_verbatim=max_verbatim)
    return g.times, g.postures, g.cluster_ids

def _insert_midpoints(clearance: Any, times: np.ndarray, q: np.ndarray, ids: np.ndarray, own: np.ndarray,
                      keys: Any, only: np.ndarray | None, stats: dict) -> tuple:
    """Where the spline through the key postures comes closer than the path margins, and the chord of the
    interval keeps the chord margins, the chord's midpoint (clear) becomes a key frame, which pulls the
    spline onto the chord: up to :data:`PATH_ROUNDS` rounds, the intervals ``only`` first (None: all),
    then those next to the new key frames. ``own``: each key frame's visit (inserted ones take their
    interval's). Returns ``(times, q, ids, own, left)``: ``left``, the intervals still too close (empty
    when the spline is clear), or at once those whose chords are not clear."""
    from mscript.models.safety import KeyCheck

    for _ in range(PATH_ROUNDS):
        bad = clearance.path_clear(times, q, keys, only)
        if not len(bad):
            return times, q, ids, own, bad
        clear = clearance.moves_clear(q[bad], keys.values[bad], keys.exact[bad], q[bad + 1], keys.values[bad + 1],
                                      keys.exact[bad + 1])
        if not clear.all():
            return times, q, ids, own, bad[~clear]
        stats["inserted"] += len(bad)
        mid_t = 0.5 * (times[bad] + times[bad + 1])
        mid_q = 0.5 * (q[bad] + q[bad + 1])
        at = bad + 1
        times = np.insert(times, at, mid_t)
        q = np.insert(q, at, mid_q, axis=0)
        ids = np.insert(ids, at, ids[bad])
        own = np.insert(own, at, own[bad])
        measured = [clearance.measure(x) for x in mid_q]
        # A half of a proven chord is proven: the chord into the new key frame inherits its chord's flag.
        keys = KeyCheck(values=np.insert(keys.values, at, [m[0] for m in measured], axis=0),
                        exact=np.insert(keys.exact, at, [m[1] for m in measured], axis=0),
                        proven=np.insert(keys.proven, at, keys.proven[at]))
        # The spline changes mostly next to the new key frames: check those intervals again.
        new_at = at + np.arange(len(at))
        only = (new_at[:, None] + np.arange(-PATH_RECHECK - 1, PATH_RECHECK + 1)[None, :]).ravel()
    return times, q, ids, own, clearance.path_clear(times, q, keys, only)


def _walk_keys(begins: Sequence[float], placements: Sequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times (m,) s, postures (m, d) rad, sizes (visits,))`` of a walk's key frames: each visit's run
    offsets after its begin."""
    return (np.concatenate([b + pl[1] for b, pl in zip(begins, placements)]),
            np.concatenate([pl[2] for pl in placements]), np.array([len(pl[1]) for pl in placements]))


def _key_checks(clearance: Any, placements: Sequence) -> Any:
    """One :class:`~mscript.models.safety.KeyCheck` for the key postures of all ``placements`` (a visit
    accepted unchecked, its KeyCheck None, is measured now, nothing proven)."""
    from mscript.models.safety import KeyCheck

    vals, exact, proven = [], [], []
    for pl in placements:
        kc = pl[3]
        if kc is None:
            for x in pl[2]:
                measured_v, measured_e = clearance.measure(x)
                vals.append(measured_v)
                exact.append(measured_e)
                proven.append(False)
        else:
            vals.extend(kc.values)
            exact.extend(kc.exact)
            proven.extend(kc.proven.tolist())
    return KeyCheck(values=np.array(vals), exact=np.array(exact), proven=np.array(proven, bool))


def _repair_walk(model: StochasticModel, clearance: Any, init: tuple | None, visits: list, placements: list,
                 begins: list, ends_at: list, drawn: list, keys_of, draw_entry, lo: np.ndarray, hi: np.ndarray,
                 n_runs: np.ndarray, stats: dict, start: int = 0,
                 path_start: int | None = None) -> tuple[int | None, np.ndarray, int]:
    """Check the visits ``start`` on of a walk drawn unchecked, all at once, and repair them in place
    (module docs: safety); the visits before ``start`` are settled, and the spline before visit
    ``path_start`` (default ``start``) is.

    1. Every key posture at the key margins (one table, one batched forward kinematics), and the move
       from ``init`` (``(posture, values, exact)`` or None) to the first at the chord margins; a visit
       that fails is drawn again, all such visits together, up to :data:`POSTURE_REDRAWS` draws in all,
       then its cluster's demonstrated runs are tried noise-free (at the chord margins).
    2. The spline through the key postures (:meth:`~mscript.models.safety.Clearance.path_clear`, the
       intervals from ``path_start``'s on). An interval that comes too close is left to
       :func:`_insert_midpoints` (which pulls the spline onto its chord) where its chord keeps the
       chord margins; where not, the visit after it is drawn again with its moves checked (from the
       visit before, inside it, to the visit after; else, for a move into it, the visit before it),
       up to :data:`PATH_REDRAW_ROUNDS` rounds, each checking again only the intervals its redraws can
       have moved.

    ``begins`` and ``ends_at`` are recomputed from ``drawn`` (the intervals drawn, before the speed
    bound) after the redraws. Returns ``(None, intervals, _)``: the key intervals the insertion rounds
    must look at (``(m,)`` int, maybe empty); or ``(v, intervals, p)``: visit ``v`` could not be made
    clear, the walk must be cut back to before it (``intervals``: those before it), and the spline is
    settled before visit ``p`` (for the next call's ``path_start``)."""
    from mscript.models.safety import KeyCheck, _Table

    def keys_clear(qs: list, level: str) -> tuple[list, list, list]:
        """Per entry of ``qs`` (key postures ``(m_i, n)``): whether all keep the ``level`` margins, values, exact."""
        t = _Table(clearance, np.concatenate(qs))
        ok = clearance._above(t, np.arange(t.n), level)
        cuts = np.cumsum([len(x) for x in qs])[:-1]
        return ([bool(o.all()) for o in np.split(ok, cuts)], np.split(t.V.copy(), cuts),
                np.split(t.E.copy(), cuts))

    def from_init(q0: np.ndarray, v0: np.ndarray, e0: np.ndarray) -> bool:
        if init is None:
            return True
        return bool(clearance.moves_clear(init[0][None], np.asarray(init[1])[None], np.asarray(init[2])[None],
                                 q0[None], v0[None], e0[None])[0])

    def accept(i: int, run: int, off: np.ndarray, q: np.ndarray, V: np.ndarray, E: np.ndarray) -> None:
        placements[i] = (run, off, q, KeyCheck(values=V, exact=E, proven=np.zeros(len(q), bool)))

    def retime() -> None:
        for i in range(max(start, 1), len(visits)):
            gap = max(drawn[i], float(np.max(np.abs(placements[i][2][0] - placements[i - 1][2][-1]) / model.speed)))
            begins[i] = ends_at[i - 1] + gap
            ends_at[i] = begins[i] + float(placements[i][1][-1])
        if start == 0:
            ends_at[0] = begins[0] + float(placements[0][1][-1])

    def demonstrated(i: int, clear) -> bool:
        """Visit ``i`` replaced by the first of its cluster's demonstrated runs, noise-free, for which
        ``clear(key postures)`` gives a KeyCheck (else None); whether one did."""
        c, r = visits[i], placements[i][0]
        for j in range(n_runs[c]):
            rr = (r + j) % n_runs[c]
            off, x = keys_of(c, rr, np.clip(model.entries[c][rr], lo, hi))
            kc = clear(x)
            if kc is not None:
                stats["fallbacks"] += 1
                placements[i] = (rr, off, x, kc)
                return True
        return False

    def redraw_checked(i: int) -> bool:
        """Draw visit ``i`` again until its key postures, the moves between them and from the visit before
        and the move to the visit after are clear: at most :data:`POSTURE_REDRAWS` draws of its run, then
        the cluster's demonstrated runs noise-free (at the chord margins); whether one was found."""
        c, r = visits[i], placements[i][0]
        pv = placements[i - 1] if i > 0 else None
        prev = init if i == 0 else (pv[2][-1], pv[3].values[-1], pv[3].exact[-1])
        nx = placements[i + 1] if i + 1 < len(visits) else None

        def clear(x: np.ndarray, level: str):
            kc = clearance.check_visit(x, prev, level)
            if kc is not None and nx is not None and not clearance.moves_clear(
                    x[-1:], kc.values[-1:], kc.exact[-1:], nx[2][:1], nx[3].values[:1], nx[3].exact[:1])[0]:
                return None
            return kc

        for attempt in range(POSTURE_REDRAWS):
            off, x = keys_of(c, r, draw_entry(c, r))
            kc = clear(x, "key")
            if kc is not None:
                stats["redraws"] += attempt + 1
                placements[i] = (r, off, x, kc)
                return True
        stats["redraws"] += POSTURE_REDRAWS
        return demonstrated(i, lambda x: clear(x, "chord"))

    none = np.zeros(0, dtype=np.int64)
    n = len(visits)
    path_start = start if path_start is None else path_start
    # 1. key postures
    ok, V, E = keys_clear([pl[2] for pl in placements[start:]], "key")
    for j, pl in enumerate(placements[start:]):
        accept(start + j, pl[0], pl[1], pl[2], V[j], E[j])
    if start == 0 and ok[0] and not from_init(placements[0][2][0], V[0][0], E[0][0]):
        ok[0] = False
    todo = [start + j for j in range(n - start) if not ok[j]]
    for _ in range(POSTURE_REDRAWS - 1):
        if not todo:
            break
        new = [keys_of(visits[i], placements[i][0], draw_entry(visits[i], placements[i][0])) for i in todo]
        okn, Vn, En = keys_clear([x for _, x in new], "key")
        stats["redraws"] += len(todo)
        left = []
        for j, i in enumerate(todo):
            if okn[j] and (i > 0 or from_init(new[j][1][0], Vn[j][0], En[j][0])):
                accept(i, placements[i][0], new[j][0], new[j][1], Vn[j], En[j])
            else:
                left.append(i)
        todo = left
    def keys_only(i: int):
        def clear(x: np.ndarray):
            okf, Vf, Ef = keys_clear([x], "chord")
            if okf[0] and (i > 0 or from_init(x[0], Vf[0][0], Ef[0][0])):
                return KeyCheck(values=Vf[0], exact=Ef[0], proven=np.zeros(len(x), bool))
            return None
        return clear

    for i in todo:
        if not demonstrated(i, keys_only(i)):
            retime()
            return i, none, path_start
    retime()
    # 2. the spline. Intervals are kept as (visit, index in it of the key frame they end at): a fallback
    # run changes a visit's number of key frames, and so the global indices after it.
    lay = {}

    def layout() -> None:
        sizes = np.array([len(pl[1]) for pl in placements])
        lay.update(sizes=sizes, first=np.r_[0, np.cumsum(sizes)[:-1]], owner=np.repeat(np.arange(n), sizes))

    def local(idx: np.ndarray) -> set:
        end = np.asarray(idx, np.int64) + 1
        v = lay["owner"][end]
        return set(zip(v.tolist(), (end - lay["first"][v]).tolist()))

    def glob(pairs) -> np.ndarray:
        if not pairs:
            return none
        v, j = np.array(sorted(pairs)).T
        return lay["first"][v] + j - 1

    def around(changed: list) -> np.ndarray:
        """The intervals into, inside and out of each visit in ``changed``, and PATH_RECHECK more on either side."""
        ch = np.array(changed, dtype=np.int64)
        if not len(ch):
            return none
        first, sizes = lay["first"], lay["sizes"]
        lo_i, hi_i = first[ch] - 1 - PATH_RECHECK, first[ch] + sizes[ch] + PATH_RECHECK
        cand = np.arange(max(int(lo_i.min()), 0), min(int(hi_i.max()), int(sizes.sum()) - 2) + 1)
        return cand[((cand[:, None] >= lo_i[None, :]) & (cand[:, None] <= hi_i[None, :])).any(axis=1)]

    def cut(v: int, changed: list, failed: set) -> tuple[int, np.ndarray, int]:
        """Give up at visit ``v``, with the intervals before it still to look at: those left to the insertion
        rounds, those the redraws can have moved (not checked again yet) and those that failed."""
        retime()
        layout()
        done = np.unique(np.concatenate([glob(pend), around(changed), glob(failed)]))
        return v, done[done + 1 < lay["first"][v]], v

    layout()
    total = int(lay["sizes"].sum())
    only = None if path_start == 0 else np.arange(max(lay["first"][path_start] - PATH_RECHECK - 2, 0), total - 1)
    pend: set = set()  # intervals left to the insertion rounds (their chords clear)
    failed: set = set()
    changed: list = []
    for _ in range(PATH_REDRAW_ROUNDS + 1):
        times, q, _ = _walk_keys(begins, placements)
        keys = _key_checks(clearance, placements)
        bad = clearance.path_clear(times, q, keys, only)
        if len(bad):
            clear = clearance.moves_clear(q[bad], keys.values[bad], keys.exact[bad], q[bad + 1], keys.values[bad + 1],
                                 keys.exact[bad + 1])
            pend |= local(bad[clear])
            bad = bad[~clear]
        if not len(bad):
            return None, glob(pend), 0
        failed = local(bad)
        # Chords that do not keep the margins: the visit after each drawn again with its moves checked,
        # else (a chord into it) the visit before it.
        changed = []
        for v in sorted({w for w, _ in failed}):
            into = (v, 0) in failed
            if redraw_checked(v):
                changed.append(v)
            elif v > 0 and into and redraw_checked(v - 1):
                changed.append(v - 1)
            else:
                return cut(v, changed, failed)
        retime()
        layout()
        # What the redraws can have moved, and the failed intervals (a redraw before one may not reach it).
        pend = {p for p in pend if p[0] not in changed}
        failed = {p for p in failed if p[0] not in changed}
        only = np.union1d(around(changed), glob(failed))
    if not failed:  # the last redraws, not checked again: their chords are clear, the insertion rounds look
        return None, np.union1d(glob(pend), around(changed)), 0
    return cut(min(w for w, _ in failed), changed, failed)
