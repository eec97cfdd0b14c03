r"""Key frames of a dense :class:`~mscript.retarget.JointPath` (paper 4.1) and playing them back.

1. **Candidates.** Every joint-angle trajectory is simplified by Lowe's
   method (:func:`~mscript.keyframes.simplify.lowe_columns`, all joints at
   once). Each frame that any joint keeps is a key-frame candidate. Joints
   that do not move keep only the two ends.
2. **Clustering.** The candidates' frame indices, normalized to [0, 1]
   (``index / (n_frames - 1)``), are clustered by Fuzzy ART
   (:func:`~mscript.keyframes.art.fuzzy_art`; complement coding, choice
   ``alpha``, fast learning ``beta = 1``). The vigilance ``rho`` bounds a
   cluster's width to ``1 - rho`` of the clip. By default it comes from a
   time window, ``rho = 1 - window / duration``, so clusters are at most
   ``window`` seconds wide whatever the clip's length.
3. **Key frames.** Each cluster gives one key frame: the frame at the centre
   of its category's interval (:func:`select_keyframes`). The first and last
   frames are always key frames.
4. **Refinement** (``refine=True``, the default; not in the paper). Lowe +
   ART bound nothing about the playback error. So keys are inserted where
   playback is worst until every joint is within ``rms_tolerance`` (RMS) and
   ``max_tolerance`` (any frame), and then keys are removed, and pairs of
   keys merged into one, while both bounds hold
   (:mod:`mscript.keyframes.refine`). ``refine=False`` is the paper's method
   alone.
5. **Fitted key postures** (``fit_postures=True``, the default; not in the
   paper). The key postures are not copied from the dense motion at the key
   frames: per joint, they are the values of least RMS error within the max
   bound for the chosen key frames, inside the joint's limits and the range
   the demonstration covers (:mod:`mscript.keyframes.fit`). The selection
   uses them: keys are removed, and pairs merged, where the values refitted
   around the change keep both bounds (stage 5 of
   :mod:`mscript.keyframes.refine`). Stages 1-4 then run on the plain spline;
   the result is checked on the played path (keys are inserted where it
   breaks a bound), and if fitted values cannot be made to keep the bounds
   there, the dense postures of stages 1-4 on the played path are used.
6. **Playback.** :meth:`KeyframeMotion.reconstruct` is the curve the timing
   stage (:func:`mscript.timing.time_segment`) runs through the key
   postures: the C2 cubic spline with zero velocity at both ends and, when
   the motion knows the robot's position limits (``position_limits=`` of
   :func:`extract_keyframes`), flattened where it would leave them
   (:class:`~mscript.timing.pathtime.QuinticPath`). So the error reported is
   the error of the motion the robot plays. ``"pchip"``
   (shape-preserving, never overshoots a key) is an alternative for study;
   the timing stage does not play it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mscript.errors import MscriptError
from mscript.keyframes.art import fuzzy_art
from mscript.keyframes.fit import FitBounds
from mscript.keyframes.refine import refine_fitted, refine_spline_keys
from mscript.keyframes.simplify import as_curve, douglas_peucker, lowe_columns

#: Playback interpolants: name -> what the docs call it.
INTERPOLATIONS = {"quintic": "quintic Hermite through key postures, velocities and accelerations",
                  "spline": "clamped C2 cubic spline", "pchip": "shape-preserving cubic (PCHIP)"}

__all__ = ["INTERPOLATIONS", "refine_keys", "interpolate", "timing_path", "KeyframeOptions", "KeyframeMotion",
           "DEMONSTRATED_POSTURES", "frame_tangents",
           "ReconstructionError", "candidates", "extract_keyframes", "select_keyframes"]


@dataclass(frozen=True)
class KeyframeOptions:
    """How key frames are chosen. The defaults were chosen with ``bench/bench_keyframes.py`` on G1 and
    checked on Talos (``floor`` and ``window`` set the paper stage; the refinement bounds the error
    whatever they are).

    Attributes:
        angular_speed: deg/s. Time is scaled by it to be compared with angles
            (see :mod:`mscript.keyframes.simplify`).
        floor: deg, Lowe's deviation floor (noise level). This is the main
            accuracy knob: smaller keeps more frames.
        max_deviation: deg or None, a hard cap on a kept chord's deviation.
        significance: Lowe's comparison ratio (1 = Lowe; > 1 keeps fewer frames).
        vigilance: Fuzzy ART vigilance in [0, 1], or None to derive it from ``window``.
        window: s, the widest cluster when ``vigilance`` is None.
        alpha: Fuzzy ART choice parameter.
        beta: Fuzzy ART learning rate (1 = fast learning).
        method: ``"lowe"`` or ``"dp"`` (Douglas-Peucker at tolerance ``floor``, for comparison).
        interpolation: how key frames are played back: ``"quintic"`` (the
            default: each key carries the demonstrated posture, velocity and
            acceleration, and each interval is the quintic Hermite curve
            through its two keys' data, :mod:`mscript.keyframes.tangent`),
            ``"spline"`` (postures only: a C2 cubic spline, zero velocity at
            both ends), both played by the timing stage as they are here,
            flattened at the position limits when :func:`extract_keyframes`
            is given them; or ``"pchip"`` (shape-preserving cubic, no
            overshoot; the timing stage does not play it).
        refine: after clustering, make the playback error bounded: insert
            keys where any joint is over ``rms_tolerance`` (RMS) or
            ``max_tolerance`` (any frame), then remove keys, and merge pairs
            of keys into one, while both bounds hold (see
            :mod:`mscript.keyframes.refine`).
        rms_tolerance, max_tolerance: deg, the bounds ``refine`` keeps.
        fit_postures: with ``refine`` and ``"spline"`` only: the key postures are
            fitted values, not the dense postures at the key frames, and keys
            are removed while fitted values keep both bounds (stage 5 of
            :mod:`mscript.keyframes.refine`; :mod:`mscript.keyframes.fit`).
    """

    angular_speed: float = 90.0
    floor: float = 2.0
    max_deviation: float | None = None
    significance: float = 1.0
    vigilance: float | None = None
    window: float = 0.1
    alpha: float = 1e-3
    beta: float = 1.0
    method: str = "lowe"
    interpolation: str = "quintic"
    refine: bool = True
    rms_tolerance: float = 3.0
    max_tolerance: float = 8.0
    fit_postures: bool = True

    def __post_init__(self) -> None:
        if not (self.angular_speed > 0 and self.floor > 0 and self.significance > 0 and self.window >= 0
                and self.alpha > 0 and 0 < self.beta <= 1 and self.method in ("lowe", "dp")
                and self.interpolation in INTERPOLATIONS and self.rms_tolerance > 0 and self.max_tolerance > 0
                and (self.vigilance is None or 0 <= self.vigilance <= 1)
                and (self.max_deviation is None or self.max_deviation > 0)):
            raise MscriptError(f"invalid key-frame options: {self}")

    def vigilance_for(self, duration: float) -> float:
        """The vigilance used for a clip of ``duration`` seconds."""
        if self.vigilance is not None:
            return self.vigilance
        if duration <= 0:
            return 1.0
        return float(np.clip(1.0 - self.window / duration, 0.0, 1.0))


#: The options of a stochastic model's sources (mscript.compose, ``mscript graph``): the
#: demonstrated postures at the key frames, not fitted ones, and postures only (the spline): the
#: model clusters and recombines postures the demonstrator took (paper 5.2; docs/keyframes.md 3b),
#: and plays new sequences of them, which have no demonstrated tangents.
DEMONSTRATED_POSTURES = KeyframeOptions(interpolation="spline", fit_postures=False)


@dataclass(frozen=True)
class ReconstructionError:
    """How far playback from the key frames is from the dense path, per joint.

    Attributes:
        joint_names: ``(n_joints,)``.
        rms_deg: ``(n_joints,)`` root-mean-square error over the frames, degrees.
        max_deg: ``(n_joints,)`` largest absolute error, degrees.
    """

    joint_names: tuple[str, ...]
    rms_deg: np.ndarray
    max_deg: np.ndarray

    @property
    def worst_rms_deg(self) -> float:
        """The largest per-joint RMS error, degrees."""
        return float(self.rms_deg.max()) if self.rms_deg.size else 0.0

    @property
    def worst_max_deg(self) -> float:
        """The largest error of any joint at any frame, degrees."""
        return float(self.max_deg.max()) if self.max_deg.size else 0.0


@dataclass(frozen=True, eq=False)
class KeyframeMotion:
    """A motion as a few key postures (paper 4.1).

    Attributes:
        times: ``(k,)`` key times, seconds from 0, strictly increasing.
        q: ``(k, n_joints)`` key postures, rad (URDF joint order of ``joint_names``).
        joint_names: ``(n_joints,)``.
        limbs: the limbs the motion drives.
        source: where it came from (a demo path, or a description).
        robot: the robot's name.
        indices: ``(k,)`` frame index of each key frame in the dense path it
            was extracted from (``-1`` where there was none).
        frames: the number of frames of that dense path.
        interpolation: how :meth:`reconstruct` plays the keys back
            (a key of :data:`INTERPOLATIONS`).
        lower, upper: ``(n_joints,)`` rad, the position limits the timing
            stage keeps the path inside, or ``None`` (then the plain curve).
        velocities, accelerations: ``(k, n_joints)`` rad/s and rad/s^2 at
            the key frames, for ``"quintic"`` (required there, None
            otherwise): the tangents the keys carry.
    """

    times: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]
    limbs: tuple[str, ...]
    source: str
    robot: str
    indices: np.ndarray
    frames: int
    interpolation: str = "spline"
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None

    def __post_init__(self) -> None:
        t, q = np.asarray(self.times), np.asarray(self.q)
        if t.ndim != 1 or q.shape != (len(t), len(self.joint_names)) or len(t) == 0:
            raise MscriptError(f"key frames need times (k,) and postures (k, {len(self.joint_names)}), "
                               f"got {t.shape} and {q.shape}")
        if self.interpolation not in INTERPOLATIONS:
            raise MscriptError(f"unknown interpolation '{self.interpolation}' "
                               f"(expected one of: {', '.join(INTERPOLATIONS)})")
        quintic = self.interpolation == "quintic"
        for name in ("velocities", "accelerations"):
            arr = getattr(self, name)
            if quintic and (arr is None or np.shape(arr) != q.shape or not np.all(np.isfinite(arr))):
                raise MscriptError(f"quintic key frames need {name} ({len(t)}, {len(self.joint_names)}), "
                                   f"finite, got {None if arr is None else np.shape(arr)}")
            if not quintic and arr is not None:
                raise MscriptError(f"only quintic key frames carry {name}")
        if np.any(np.diff(t) <= 0):
            raise MscriptError("key-frame times must be strictly increasing")
        if (self.lower is None) != (self.upper is None) or (self.lower is not None and not (
                np.shape(self.lower) == np.shape(self.upper) == (len(self.joint_names),)
                and np.all(np.asarray(self.lower) <= np.asarray(self.upper)))):
            raise MscriptError(f"key-frame position limits need lower <= upper, both ({len(self.joint_names)},)")

    @property
    def n_keyframes(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    @property
    def compression(self) -> float:
        """Dense frames per key frame."""
        return self.frames / self.n_keyframes

    def reconstruct(self, times: np.ndarray) -> np.ndarray:
        """``(m, n_joints)`` postures (rad) at ``(m,)`` times (s), interpolated through the key postures.

        The interpolant is :attr:`interpolation`; for ``"quintic"``, and for
        ``"spline"`` with :attr:`lower` and :attr:`upper` set, the timing
        stage's path through the key frames (clipped to the limits, flattened
        where the curve would leave them: :func:`timing_path`). Times outside
        the key times hold the first or last posture.
        """
        if self.interpolation == "quintic":
            return timing_path(self.times, self.q, times, self.lower, self.upper, self.velocities,
                               self.accelerations)
        if self.interpolation == "spline" and self.lower is not None:
            return timing_path(self.times, self.q, times, self.lower, self.upper)
        return interpolate(self.times, self.q, times, self.interpolation)

    def error(self, path) -> ReconstructionError:
        """Playback error against the dense ``path`` (a :class:`~mscript.retarget.JointPath`), per joint.

        The key times count from the path's first frame (as :func:`extract_keyframes` makes them)."""
        if tuple(path.joint_names) != tuple(self.joint_names):
            raise MscriptError("the path and the key frames have different joints")
        t = np.asarray(path.times, dtype=float)
        diff = np.degrees(self.reconstruct(t - t[0]) - path.q) if len(t) else np.zeros((0, len(self.joint_names)))
        rms = np.sqrt(np.mean(diff ** 2, axis=0)) if len(diff) else np.zeros(len(self.joint_names))
        mx = np.abs(diff).max(axis=0) if len(diff) else np.zeros(len(self.joint_names))
        return ReconstructionError(self.joint_names, rms, mx)


def interpolate(key_times: np.ndarray, key_q: np.ndarray, times: np.ndarray, kind: str = "spline") -> np.ndarray:
    """``(m, n)`` values at ``(m,)`` times through ``(k, n)`` keys at ``(k,)`` times.

    ``"spline"``: a C2 cubic spline with zero slope at both ends (what the
    timing stage fits through postures). ``"pchip"``: shape-preserving
    cubic. With two keys, both are the smooth (zero-end-slope) cubic step.
    Outside the key times the end values are held.
    """
    key_times = np.asarray(key_times, dtype=float)
    key_q = np.asarray(key_q, dtype=float)
    t = np.clip(np.asarray(times, dtype=float), key_times[0], key_times[-1])
    if len(key_times) == 1:
        return np.tile(key_q[0], (len(t), 1))
    if kind == "quintic":
        raise MscriptError("quintic key frames need their velocities: use KeyframeMotion.reconstruct or timing_path")
    if kind == "pchip" and len(key_times) > 2:
        from scipy.interpolate import PchipInterpolator

        return PchipInterpolator(key_times, key_q, axis=0, extrapolate=False)(t)
    if kind not in INTERPOLATIONS:
        raise MscriptError(f"unknown interpolation '{kind}' (expected one of: {', '.join(INTERPOLATIONS)})")
    return _clamped_cubic(key_times, key_q, t)


def timing_path(key_times: np.ndarray, key_q: np.ndarray, times: np.ndarray, lower: np.ndarray | None,
                upper: np.ndarray | None, velocities: np.ndarray | None = None,
                accelerations: np.ndarray | None = None) -> np.ndarray:
    """``(m, n)`` rad: the path :func:`mscript.timing.time_segment` plays through ``(k, n)`` key postures at
    ``(k,)`` key times, at ``(m,)`` times (held outside the keys).

    The same construction: postures clipped to ``[lower, upper]`` ``(n,)``
    rad (None: no limits), then :class:`~mscript.timing.pathtime.QuinticPath`
    on ``s = time - first key time``: the clamped C2 spline, or with key
    ``velocities`` (and ``accelerations``) ``(k, n)`` rad/s (rad/s^2) the
    quintic Hermite curve through them, with the knots around any interval
    that would leave the limits flattened (zero slope and curvature). Where
    no joint comes near a limit this is the plain curve.
    """
    from mscript.timing.pathtime import QuinticPath

    key_times = np.asarray(key_times, dtype=float)
    q = np.asarray(key_q, dtype=float)
    if lower is not None:
        lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        q = np.clip(q, lower, upper)
    s = np.clip(np.asarray(times, dtype=float), key_times[0], key_times[-1]) - key_times[0]
    if len(key_times) == 1:
        return np.tile(q[0], (len(s), 1))
    return QuinticPath(key_times - key_times[0], q, lower, upper, v=velocities, a=accelerations)(s)


#: deg: the fit aims this far inside the max bound (the penalty leaves constraints a little broken).
FIT_MARGIN = 0.05
#: deg: the fitted curve is kept this far inside the position limits at every frame, so that the timing
#: stage (which flattens only within 1e-5 rad of a limit) plays it as the plain spline, and the playback
#: need not build its path (more than :data:`NEAR_LIMIT` inside).
LIMIT_MARGIN = 1.0


def fit_bounds(Y: np.ndarray, max_deg: float, limits_deg: tuple[np.ndarray, np.ndarray] | None) -> FitBounds:
    """The bounds of the key-value fit (:mod:`mscript.keyframes.fit`) for dense angles ``Y`` ``(n, j)``
    degrees: every frame within ``max_deg`` of the dense angle and :data:`LIMIT_MARGIN` inside the limits
    ``(lower, upper)`` ``(j,)`` degrees (if given); every key value within the limits and within the range
    the demonstration covers (its min and max per joint)."""
    lo, hi = Y - max_deg, Y + max_deg
    klo, khi = Y.min(axis=0), Y.max(axis=0)
    if limits_deg is not None:
        lower, upper = limits_deg
        lo = np.maximum(lo, lower + min(LIMIT_MARGIN, max_deg / 2))
        hi = np.minimum(hi, upper - min(LIMIT_MARGIN, max_deg / 2))
        klo = np.maximum(klo, lower + min(LIMIT_MARGIN, max_deg / 2))
        khi = np.minimum(khi, upper - min(LIMIT_MARGIN, max_deg / 2))
        khi = np.maximum(khi, klo)
    return FitBounds(Y, lo, hi, klo, khi)


#: rad: a joint whose plain spline stays this far inside its limits everywhere is played as the plain
#: spline by the timing stage (it flattens only where the curve comes within 1e-5 rad of a limit).
NEAR_LIMIT = 0.01


def _spline_range(x: np.ndarray, y: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(min, max)``, each ``(n,)``, of the cubic Hermite curve through ``y`` ``(k, n)`` with slopes ``m``
    at ``x`` ``(k,)``, everywhere (not only at samples): the knots and each piece's interior turning points."""
    h = np.diff(x)[:, None]
    d = np.diff(y, axis=0) / h
    m0, m1 = m[:-1], m[1:]
    c2 = (3 * d - 2 * m0 - m1) / h
    c3 = (m0 + m1 - 2 * d) / h ** 2
    lo, hi = y.min(axis=0), y.max(axis=0)
    # p'(u) = m0 + 2 c2 u + 3 c3 u^2 = 0 on (0, h)
    a, b, c = 3 * c3, 2 * c2, m0
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.where(disc >= 0, disc, np.nan))
        quad = np.abs(a) > 1e-12 * (np.abs(b) + np.abs(c) + 1e-300)
        cands = [np.where(quad, (-b - root) / (2 * a), -c / b), np.where(quad, (-b + root) / (2 * a), np.nan)]
    for u in cands:
        ok = np.isfinite(u) & (u > 0) & (u < h)
        val = np.where(ok, ((c3 * u + c2) * u + m0) * u + y[:-1], np.nan)
        lo = np.fmin(lo, np.nanmin(np.where(ok, val, np.inf), axis=0))
        hi = np.fmax(hi, np.nanmax(np.where(ok, val, -np.inf), axis=0))
    return lo, hi


def _timing_playback(times: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray):
    """``playback(keys, values=None) -> (n, j)`` degrees at every frame, for
    :func:`~mscript.keyframes.refine.refine_spline_keys` and
    :func:`~mscript.keyframes.refine.refine_fitted`: the timing path through ``q[keys]`` (``q`` ``(n, j)``
    rad), or through key values ``(k, j)`` degrees (:func:`timing_path`). Joints are independent in it,
    and a joint whose plain spline stays :data:`NEAR_LIMIT` inside its limits everywhere is the plain
    spline; only the others are built as :class:`~mscript.timing.pathtime.QuinticPath`."""
    from mscript.keyframes.refine import spline_slopes, spline_values
    from mscript.timing.pathtime import QuinticPath

    t = np.asarray(times, dtype=float)

    def playback(keys: np.ndarray, values_deg: np.ndarray | None = None) -> np.ndarray:
        tk = t[keys]
        qk = np.clip(q[keys] if values_deg is None else np.radians(values_deg), lower, upper)
        m = spline_slopes(tk, qk)
        out = spline_values(tk, qk, m, t)
        if len(keys) > 1:
            lo, hi = _spline_range(tk, qk, m)
            near = (hi > upper - NEAR_LIMIT) | (lo < lower + NEAR_LIMIT)
            if near.any():
                out[:, near] = QuinticPath(tk - tk[0], qk[:, near], lower[near], upper[near])(t - tk[0])
        return np.degrees(out)

    return playback


def _clamped_cubic(key_times: np.ndarray, key_q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The clamped (zero end slopes) C2 cubic spline through ``(k, n)`` keys,
    at ``(m,)`` times inside ``[key_times[0], key_times[-1]]``.

    The same curve as ``scipy.interpolate.CubicSpline(..., bc_type="clamped")``
    (equal to ~1e-12 of the values' scale), without importing scipy: the knot
    slopes come from the timing stage's solver
    (:func:`mscript.timing.pathtime._clamped_spline`), and each interval is
    evaluated as scipy's piecewise polynomial is, Horner in ``t - t_i``.
    """
    from mscript.timing.pathtime import _clamped_spline

    y = key_q.reshape(len(key_times), -1)
    slope, _ = _clamped_spline(key_times, y)
    h = np.diff(key_times)[:, None]
    delta = np.diff(y, axis=0) / h
    s0, s1 = slope[:-1], slope[1:]
    c3 = (s0 + s1 - 2 * delta) / h ** 2          # coefficients per interval, highest power first
    c2 = (3 * delta - 2 * s0 - s1) / h
    i = np.clip(np.searchsorted(key_times, t, side="right") - 1, 0, len(key_times) - 2)
    dx = (t - key_times[i])[:, None]
    out = ((c3[i] * dx + c2[i]) * dx + s0[i]) * dx + y[:-1][i]
    return out.reshape((len(t),) + key_q.shape[1:])


def _errors(times, q, keys, kind):
    """``(n, j)`` absolute playback errors (same unit as ``q``) for key indices ``keys``."""
    return np.abs(interpolate(times[keys], q[keys], times, kind) - q)


def refine_keys(times: np.ndarray, q_deg: np.ndarray, keys: np.ndarray, rms_tolerance: float,
                max_tolerance: float, kind: str = "spline", prune: bool = True, playback=None) -> np.ndarray:
    """Key indices whose playback is within both tolerances on every column of ``q_deg``.

    Args:
        times: ``(n,)`` s. q_deg: ``(n, j)`` degrees (only moving joints need be passed).
        keys: ``(k,)`` starting key indices (sorted, ends included).
        rms_tolerance, max_tolerance: deg, per column.
        kind: the interpolant (see :func:`interpolate`). ``"spline"`` uses
            :func:`~mscript.keyframes.refine.refine_spline_keys` (batched);
            the others the plain loop below.
        prune: after inserting, drop keys whose removal keeps both bounds,
            trying first those whose posture the neighbours predict best.
        playback: for ``"spline"``, the curve the keys are really played as
            (see :func:`~mscript.keyframes.refine.refine_spline_keys`).

    Insertion: while some column breaks a bound, the frame where it is worst
    becomes a key (for the max bound, the frame of the largest error of any
    column; for the RMS bound, the worst frame of the worst column). This
    always ends: with every frame a key the error is zero.
    """
    n = len(times)
    if kind == "spline":
        return refine_spline_keys(times, q_deg, keys, rms_tolerance, max_tolerance, prune, playback)
    keys = sorted(set(int(k) for k in keys) | {0, n - 1})
    if q_deg.shape[1] == 0 or n <= 2:
        return np.array(keys, dtype=int)

    def ok(e: np.ndarray) -> bool:
        return bool(e.max() <= max_tolerance and np.sqrt((e ** 2).mean(axis=0)).max() <= rms_tolerance)

    while True:
        e = _errors(times, q_deg, keys, kind)
        worst = e.max(axis=1)
        if worst.max() > max_tolerance:
            f = int(np.argmax(worst))
        else:
            rms = np.sqrt((e ** 2).mean(axis=0))
            if rms.max() <= rms_tolerance:
                break
            f = int(np.argmax(e[:, int(np.argmax(rms))]))
        if f in keys:                     # cannot happen for an interpolant through the keys; be safe
            break
        keys = sorted(keys + [f])
    if prune and len(keys) > 2:
        k = np.array(keys)
        # how well the neighbours predict each interior key (linear), in degrees: try the easiest first
        prev, nxt = k[:-2], k[2:]
        w = ((times[k[1:-1]] - times[prev]) / (times[nxt] - times[prev]))[:, None]
        pred = (1 - w) * q_deg[prev] + w * q_deg[nxt]
        order = k[1:-1][np.argsort(np.abs(pred - q_deg[k[1:-1]]).max(axis=1), kind="stable")]
        current = set(keys)
        for cand in order.tolist():
            trial = sorted(current - {cand})
            if ok(_errors(times, q_deg, trial, kind)):
                current.discard(cand)
        keys = sorted(current)
    return np.array(keys, dtype=int)


def candidates(path, options: KeyframeOptions | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """Key-frame candidates of ``path``: (sorted union ``(c,)``, per-joint kept indices).

    Joints whose angle never changes contribute only the first and last frames.
    """
    options = options or KeyframeOptions()
    n = path.n_frames
    q = np.asarray(path.q, dtype=float)
    ends = np.array([0, n - 1]) if n > 1 else np.array([0])
    per_joint = [ends] * q.shape[1]
    moving = np.flatnonzero(np.ptp(q, axis=0) > 0) if n > 2 else np.array([], dtype=int)
    if len(moving):
        x, y = as_curve(path.times, q[:, moving], options.angular_speed)
        if options.method == "dp":
            kept = [douglas_peucker(x, y[:, c], options.floor) for c in range(len(moving))]
        else:
            kept = lowe_columns(x, y, options.floor, options.max_deviation, options.significance)
        for j, k in zip(moving.tolist(), kept):
            per_joint[j] = k
    union = np.unique(np.concatenate(per_joint)) if per_joint else np.arange(min(n, 1))
    return union, per_joint


def select_keyframes(cands: np.ndarray, n_frames: int, vigilance: float, alpha: float = 1e-3,
                     beta: float = 1.0) -> np.ndarray:
    """Key-frame indices ``(k,)`` from candidate indices ``(c,)``: one per Fuzzy ART cluster, plus the ends.

    A cluster's key frame is the centre of its category: Fuzzy ART codes a
    category as the interval ``[u, v]`` of the inputs it has learnt (with
    ``beta = 1``: from its first to its last candidate), and the frame
    nearest ``(u + v) / 2`` stands for it (ties go to the earlier frame). It
    need not be a candidate itself: two joints turning two frames apart give
    the frame between them.
    """
    cands = np.unique(np.asarray(cands, dtype=int))
    if n_frames <= 1:
        return np.zeros(min(n_frames, 1), dtype=int)
    art = fuzzy_art(cands / (n_frames - 1), vigilance, alpha, beta)
    # the categories' intervals, back in frames (beta = 1: the first and last frame each has learnt)
    u, v = np.asarray(art.intervals, dtype=float).T * (n_frames - 1)
    centre = np.ceil((u + v) / 2 - 0.5 - 1e-9).astype(int)      # nearest; a tie goes to the earlier frame
    centre = np.clip(centre, 0, n_frames - 1)
    return np.union1d(centre, [0, n_frames - 1]).astype(int)


@dataclass(frozen=True, eq=False)
class PathView:
    """The parts of a :class:`~mscript.retarget.JointPath` that key-frame
    extraction reads, for any dense joint path (a composed piece, a plot).

    Attributes: ``robot`` name, ``times`` ``(n,)`` s, ``q`` ``(n, n_joints)``
    rad, ``joint_names``, ``limbs``.
    """

    robot: str
    times: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]
    limbs: tuple[str, ...] = ()

    @property
    def n_frames(self) -> int:
        return int(len(self.times))

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0


def extract_keyframes(path, options: KeyframeOptions | None = None, *, source: str = "",
                      position_limits: tuple[np.ndarray, np.ndarray] | None = None) -> KeyframeMotion:
    """Key frames of a dense joint path (paper 4.1; see the module docstring).

    Args:
        path: a :class:`~mscript.retarget.JointPath` (times ``(n,)`` s, q ``(n, n_joints)`` rad).
        options: :class:`KeyframeOptions`.
        source: recorded in the result (e.g. the demo's path).
        position_limits: ``(lower, upper)``, each ``(n_joints,)`` rad: the
            robot's position limits (``robot.lower, robot.upper``). With them
            the playback, and so the refinement's bounds and the reported
            error, is the timing stage's path, which is flattened where the
            spline would leave the limits; without them, the plain spline.
    """
    options = options or KeyframeOptions()
    n = path.n_frames
    if n == 0:
        raise MscriptError(f"{source or 'the motion'}: no frames to take key frames from")
    q_all = np.asarray(path.q, dtype=float)
    lower = upper = None
    if position_limits is not None:
        lower, upper = (np.array(a, dtype=float) for a in position_limits)
        if lower.shape != (q_all.shape[1],) or upper.shape != lower.shape or np.any(lower > upper):
            raise MscriptError(f"{source or 'the motion'}: position limits need lower <= upper, "
                               f"both ({q_all.shape[1]},), got {lower.shape} and {upper.shape}")
    cands, _ = candidates(path, options)
    fitted = None
    keys = select_keyframes(cands, n, options.vigilance_for(path.duration), options.alpha, options.beta)
    if options.interpolation == "quintic":
        return _extract_quintic(path, options, keys, source, lower, upper)
    if options.refine and n > 2:
        moving = np.flatnonzero(np.ptp(q_all, axis=0) > 0)
        t = np.asarray(path.times, dtype=float)
        playback = None
        if lower is not None and options.interpolation == "spline":
            playback = _timing_playback(t, q_all[:, moving], lower[moving], upper[moving])
        Y = np.degrees(q_all[:, moving])
        fit = options.fit_postures and options.interpolation == "spline" and len(moving) > 0
        # with fitted postures, stages 1-4 run on the plain spline only; stage 5 checks the playback
        first = refine_keys(t, Y, keys, options.rms_tolerance, options.max_tolerance, options.interpolation,
                            playback=None if fit else playback)
        out = None
        if fit:
            fb = fit_bounds(Y, options.max_tolerance - FIT_MARGIN,
                            None if lower is None else (np.degrees(lower[moving]), np.degrees(upper[moving])))
            out = refine_fitted(t, Y, first, options.rms_tolerance, options.max_tolerance, fb, playback)
        if out is not None:
            keys, fitted = out[0], np.radians(out[1])
            fitted[[0, -1]] = q_all[keys[[0, -1]]][:, moving]      # pinned to the dense ends (exactly, in rad)
        elif fit and playback is not None:      # the fitted values could not keep the bounds when played
            keys = refine_keys(t, Y, first, options.rms_tolerance, options.max_tolerance, options.interpolation,
                               playback=playback)
        else:
            keys = first
    times = np.asarray(path.times, dtype=float)[keys] - float(path.times[0])
    q = np.array(q_all[keys], dtype=float)
    if fitted is not None:
        q[:, moving] = fitted
    for a in (times, q, keys) + ((lower, upper) if lower is not None else ()):
        a.setflags(write=False)
    return KeyframeMotion(times=times, q=q, joint_names=tuple(path.joint_names), limbs=tuple(path.limbs),
                          source=source, robot=path.robot, indices=keys, frames=n,
                          interpolation=options.interpolation, lower=lower, upper=upper)


def _quintic_timing_playback(t: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, lower: np.ndarray,
                             upper: np.ndarray):
    """``playback(keys) -> (n, j)`` degrees at every frame: the timing stage's path through the key data
    ``q, v, a`` ``(n, j)`` (rad, rad/s, rad/s^2) of frames ``keys`` (:func:`timing_path`). A joint whose
    plain quintic stays :data:`NEAR_LIMIT` inside its limits at every frame is the plain quintic; only
    the others are built as :class:`~mscript.timing.pathtime.QuinticPath` (which flattens them)."""
    from mscript.keyframes.tangent import quintic_playback
    from mscript.timing.pathtime import QuinticPath

    qc = np.clip(q, lower, upper)

    def playback(keys: np.ndarray) -> np.ndarray:
        out = quintic_playback(t, qc, v, a, keys)
        near = np.any((out > upper - NEAR_LIMIT) | (out < lower + NEAR_LIMIT), axis=0)
        if near.any() and len(keys) > 1:
            tk = t[keys]
            out[:, near] = QuinticPath(tk - tk[0], qc[keys][:, near], lower[near], upper[near],
                                       v=v[keys][:, near], a=a[keys][:, near])(t - tk[0])
        return np.degrees(out)

    return playback


def frame_tangents(path, position_limits: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The velocity and acceleration a key frame at each frame of ``path`` carries: ``(v, a)``, each
    ``(n, n_joints)``, rad/s and rad/s^2. The dense motion's own
    (:func:`~mscript.keyframes.tangent.frame_derivatives`), zero velocity at the first and last frame
    (the motion starts and ends at rest), and with ``position_limits`` ``(lower, upper)`` ``(n_joints,)``
    rad, at a frame on a limit zero velocity and the acceleration away from it, as the timing stage
    plays a key there (:func:`~mscript.keyframes.tangent.limit_key_data`)."""
    from mscript.keyframes.tangent import frame_derivatives, limit_key_data

    q = np.asarray(path.q, dtype=float)
    v, a = frame_derivatives(np.asarray(path.times, dtype=float), q)
    if len(v):
        v[[0, -1]] = 0.0
    if position_limits is not None and len(v):
        lower, upper = (np.asarray(x, dtype=float) for x in position_limits)
        limit_key_data(np.clip(q, lower, upper), v, a, lower, upper)
    return v, a


def _extract_quintic(path, options: KeyframeOptions, keys: np.ndarray, source: str,
                     lower: np.ndarray | None, upper: np.ndarray | None) -> KeyframeMotion:
    """:func:`extract_keyframes` for ``"quintic"`` key frames (:mod:`mscript.keyframes.tangent`): the
    paper's key frames ``keys``, refined (``options.refine``) so that the playback, which is the timing
    stage's path through the keys' postures, velocities and accelerations, keeps both bounds."""
    from mscript.keyframes.tangent import refine_quintic_keys

    n = path.n_frames
    t = np.asarray(path.times, dtype=float)
    q_all = np.asarray(path.q, dtype=float)
    v, a = frame_tangents(path, None if lower is None else (lower, upper))
    if options.refine and n > 2:
        moving = np.flatnonzero(np.ptp(q_all, axis=0) > 0)
        playback = limits_deg = None
        if lower is not None and len(moving):
            playback = _quintic_timing_playback(t, q_all[:, moving], v[:, moving], a[:, moving],
                                                lower[moving], upper[moving])
            limits_deg = (np.degrees(lower[moving]), np.degrees(upper[moving]))
        q_key = q_all[:, moving] if lower is None else np.clip(q_all[:, moving], lower[moving], upper[moving])
        keys = refine_quintic_keys(t, np.degrees(q_key), np.degrees(v[:, moving]),
                                   np.degrees(a[:, moving]), keys, options.rms_tolerance,
                                   options.max_tolerance, playback, limits_deg)
    keys = np.asarray(keys, dtype=np.int64)
    times = t[keys] - float(t[0])
    q, vk, ak = (np.array(x[keys], dtype=float) for x in (q_all, v, a))
    for arr in (times, q, keys, vk, ak) + ((lower, upper) if lower is not None else ()):
        arr.setflags(write=False)
    return KeyframeMotion(times=times, q=q, joint_names=tuple(path.joint_names), limbs=tuple(path.limbs),
                          source=source, robot=path.robot, indices=keys, frames=n,
                          interpolation="quintic", lower=lower, upper=upper, velocities=vk, accelerations=ak)
