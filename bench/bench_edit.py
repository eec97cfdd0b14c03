"""Motion-editing benchmark (issue 5, "Edits"): rotate, scale and their round trip on the robot.

    OMP_NUM_THREADS=1 python bench/bench_edit.py [--robot g1] [--tol 0.05] [--radius 0.2] [--still 0.15]
                                                 [--bvh-only] [--no-run] [--cache DIR | --no-cache]

On every clip in ../shared/demos that is not a walk (the 18 BVH clips of
bench_keyframes.py plus the Xsens MVNX take and the Emokine position CSV;
``--bvh-only``: the 18), normalized (:func:`mscript.retarget.normalize`),
retargeted to the G1 with the default limbs ("upper body": both arms, head,
torso), per arm that moves (largest distance of its wrist target from its
mean position above ``--still``, 0.15 arm lengths; still arms are printed
but not counted):

* **rotate 30deg**: IK of ``rotate(t, 30deg, "z")`` against IK of ``t``. The
  robot's wrist by FK, relative to its shoulder, in its body frame (z up):
  the azimuth ``atan2(y, x)`` about the shoulder's vertical axis; per frame the
  change after minus before, wrapped to (-180, 180]. Its mean over the
  *reachable* frames: both IK solutions track their wrist target within
  ``--tol`` (5 % of the arm length, 16 mm on the G1) and the wrist is at least
  ``--radius`` (0.2 arm lengths, 65 mm) from the vertical axis before and
  after (nearer, a tracking error of a few mm is tens of degrees of azimuth).
  5 %: the tracked clips' median wrist errors are 0.1-3.6 % and an IK that
  misses by more is fighting a joint limit or the keep-out (the exclusion
  table says which). With 2 % every mean is within 0.6 deg of the 5 % one; with 10 %
  the bow's left arm drops to 22.1 deg (hanging beside the hip, the keep-out
  holds the original wrist 5-10 % off its target on 70 % of the frames, and
  the arm turned outward no longer is). Target: 30 +/- 3.
  Also printed: the mean over every frame with the radius, reachable or not ("all").
* **scale 1.5**: IK of ``scale(t, 1.5)``. RMS distance of the robot's FK wrist,
  projected onto the motion plane, from the plane's centroid, after over
  before, on the frames where nothing clamps: scale's reach clamp did not
  touch the frame (the scaled target equals the unclamped scaling, eqs.
  10-11 with :func:`fit_plane` and :func:`shape_centroid` exactly as the
  edit computes them, to 1e-9; quiet corrections below 0.5 % count as clamps
  too) and both IK solutions track within ``--tol``. The plane and centroid
  are the ones the edit scales about: :func:`fit_plane` and
  :func:`shape_centroid` of the wrist *targets* (the FK wrist, relative to the
  shoulder in arm lengths, is in the same coordinates). Not those of the
  robot's FK path: on the half-size Xsens take (right arm) its 3 % untracked
  frames (up to 0.34 arm lengths off) move the FK path's plane and
  arc-length centroid, which gave 2.01 where the robot follows 97 % of the
  frames within 0.4 % (about the targets' plane: 1.495). The distance is in
  the plane (the offset across the plane is kept by the edit, not scaled).
  Target: 1.5 +/- 10 %. Arms with fewer than 10 such frames get no verdict
  ("-"): reported, not counted.
  Also printed: "refit", the same ratio about the scaled targets' own
  refitted plane and centroid, which the clamped frames pull toward the
  shoulder (it is the law only where nothing at all clamps); and "half", the
  same figure for the clip at half size (``scale 0.5`` first, then 1.5: the
  law on a motion that mostly stays in reach, so the arms that clamp almost
  everywhere at full size get a number too).
* **round trip**: IK of ``rotate(rotate(t, 30deg), -30deg)`` against IK of
  ``t``: RMS (and largest) joint-angle difference over the arm's joints and
  all frames, degrees. Target: RMS <= 1 deg. The same against the plain
  retargeting of the clip (``retarget(demo, robot, cache=...)``, what
  ``mscript run`` plays for an unedited clip; ``--no-cache`` computes it afresh).
* **run** (skipped with ``--no-run``): what ``mscript run`` makes of the same
  edits, :func:`mscript.edit.apply_edits` with the robot (which holds an edit
  back where the arm would enter the body, docs/editing.md "Body
  clearance"): the share of frames where ``rotate 30deg`` and ``scale 1.5`` are
  held back, and the round trip of the script ``rotate 30deg rotate -30deg``.

Why the figures use the plain edit (rotate/scale, then ``solve``) and not
``apply_edits``: the figures are laws of the edits themselves (the
direction transformation turns the motion by the angle, the magnitude
scaling scales it by the factor). ``apply_edits`` deliberately plays a
*partial* edit where the full one would take the arm into the body, so on
those frames it breaks the law by design; measuring it would mix the edit
with the clearance policy. The plain edit's frames that the robot cannot
follow (IK error above ``--tol``: position and speed limits, the keep-out)
are excluded from the figure and their share is printed, with the cause
(second table: at a position limit, at a speed limit, at the keep-out, or
none of them). The run columns show what the clearance policy changes.

The FK is :func:`mscript.retarget.ik._fk_points` (the solver's compiled
kinematics, all frames at once), checked against ``ArmProblem.points`` on a
few frames. The whole benchmark takes 30-45 s (IK is 0.01-0.3 s a solve).
Exit code 0 always; PASS/MISS per figure on the last lines.

Measured (Sun Dec 13 19:53-19:55 UTC 2026, 2-core machine shared with other jobs,
OMP_NUM_THREADS=1, defaults, 20 clips, 31-43 s; the table is in docs/editing.md "Benchmark"):

    20 clips, 19 with a moving arm, 29 moving arms (11 still arms not counted)
    PASS rotate 30deg: 27/29 moving arms, 18/19 clips; mean change 29.01-30.16 deg; not
         measurable (no reachable frame): test_mocap.bvh left, test_mocap.mvnx left (the Xsens
         left hand is across the body, inside the keep-out: the plain retargeting misses it by
         a median 36 % of the arm length)
    PASS scale 1.5: 19/29 moving arms, 14/19 clips, ratio 1.487-1.545; not measurable (< 10
         unclamped, tracked frames): call left, guide_proud right, respond left, raise-up-both
         right, wave-left-hand left, Xsens right, both Emokine arms (the arm nearly straight:
         69-100 % clamped at reach) and the Xsens left arm in both formats
    PASS rotate 30deg rotate -30deg: 29/29, RMS <= 8.1e-9 deg, max 1.5e-7 deg
    info scale 1.5 of the half-size clip: 27/29 within (1.459-1.523), 2 not measurable
    info run round trip (apply_edits): 22/29 <= 1 deg; 3.98-38.0 deg on bow right, kick right,
         dance (both), Xsens left (both formats), Emokine right: each edit was kept clear against
         the previous edit's output. Since apply_edits checks a run of rotations about one axis as
         its net turn (19:58 UTC, mscript/edit/clearance.py _merge_rotations): 29/29 arms, worst
         0.00 deg; the other figures the same (25 s).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mscript.demos import SUPPORTED_EXTENSIONS, read_demo  # noqa: E402
from mscript.edit import apply_edits, fit_plane, rotate, scale, shape_centroid  # noqa: E402
from mscript.retarget import LIMBS, Cache, normalize, retarget, solve  # noqa: E402
from mscript.retarget.ik import (BOUND_POSITION, BOUND_VELOCITY, KeepoutWarning, _fk_points,  # noqa: E402
                                 arm_problem, keepout_clearance)
from mscript.robots import load_robot  # noqa: E402
from mscript.semantics.lower import Edit  # noqa: E402

DEMOS = REPO.parent / "shared" / "demos"
#: Walks (by the MANIFEST's description): excluded, as the issue says (the same as bench_keyframes.py).
WALKS = ("dataset-1_walk_normal_001.bvh", "neutral_01_000.bvh", "131_01.bvh")
SIDES = ("left", "right")
ANGLE_DEG, FACTOR = 30.0, 1.5
AZ_TOL_DEG, SCALE_TOL, RT_TOL_DEG = 3.0, 0.10, 1.0
MIN_FRAMES = 10
#: keep-out: a control point within the margin plus this (m) counts as against the body (as keep_clear)
KEEPOUT_BUFFER = 0.005


def clips(bvh_only: bool) -> list[Path]:
    """The non-walk clips under ``DEMOS`` that :func:`read_demo` reads, sorted by name."""
    exts = {".bvh"} if bvh_only else set(SUPPORTED_EXTENSIONS)
    return sorted((p for p in DEMOS.rglob("*") if p.suffix.lower() in exts and p.name not in WALKS),
                  key=lambda p: (p.suffix.lower() != ".bvh", p.name))


@dataclass(frozen=True)
class ArmResult:
    """One clip and arm. Angles in degrees; shares in [0, 1]; ``nan`` where nothing was measurable.

    Attributes:
        clip, side: the clip's file name, ``"left"``/``"right"``.
        frames: frames of the clip.
        extent: largest distance of the wrist target from its mean, arm lengths.
        moving: ``extent`` above the ``--still`` threshold.
        az: mean azimuth change over the reachable frames (target 30).
        az_all: the same over every frame with the radius, reachable or not.
        az_n, az_share: reachable frames, and their share of all frames.
        az_excl: ``(radius, ik_orig, ik_edit)`` shares of all frames excluded for each reason (they overlap).
        ratio: RMS in-plane distance from the centroid, scaled over original, on unclamped frames.
        refit: the same with the scaled path's own plane and centroid.
        sc_n, sc_share: unclamped frames, and their share.
        sc_clamp: share of frames scale's reach clamp touched.
        sc_excl: share of frames where IK of the scaled motion misses its wrist target.
        rt_rms, rt_max: round trip vs IK of the original, over the arm's joints.
        rt_plain: round trip RMS vs the plain retargeting.
        held_rot, held_scale: share of frames ``apply_edits`` holds ``rotate 30deg`` / ``scale 1.5`` back.
        held_back: share of frames it holds the ``rotate -30deg`` of ``rotate 30deg rotate -30deg`` back.
        rt_run: joint RMS of ``apply_edits(rotate 30deg, rotate -30deg)`` vs IK of the original.
        rt_exact: IK of the round trip equals IK of the original bit for bit (all joints).
        h_ratio: ``ratio`` for the clip at half size (``scale 0.5`` first), with each path's own
            plane and centroid, on its unclamped, tracked frames; ``nan`` below MIN_FRAMES.
        h_clamp, h_share: its clamped share, and the share it is measured on.
        causes: ``{"rotate": (limit, speed, keepout, none), "scale": ...}`` shares of the IK-excluded frames.
    """

    clip: str
    side: str
    frames: int
    extent: float
    moving: bool
    az: float
    az_all: float
    az_n: int
    az_share: float
    az_excl: tuple[float, float, float]
    ratio: float
    refit: float
    sc_n: int
    sc_share: float
    sc_clamp: float
    sc_excl: float
    rt_rms: float
    rt_max: float
    rt_plain: float
    held_rot: float
    held_scale: float
    held_back: float
    rt_run: float
    rt_exact: bool
    h_ratio: float
    h_clamp: float
    h_share: float
    causes: dict

    @property
    def az_ok(self) -> bool | None:
        """True/False: within 30 +/- 3; None: fewer than MIN_FRAMES reachable frames."""
        return None if self.az_n < MIN_FRAMES else abs(self.az - ANGLE_DEG) <= AZ_TOL_DEG

    @property
    def scale_ok(self) -> bool | None:
        return None if self.sc_n < MIN_FRAMES else abs(self.ratio / FACTOR - 1.0) <= SCALE_TOL

    @property
    def half_ok(self) -> bool | None:
        return None if not np.isfinite(self.h_ratio) else abs(self.h_ratio / FACTOR - 1.0) <= SCALE_TOL

    @property
    def rt_ok(self) -> bool:
        return self.rt_rms <= RT_TOL_DEG


def fk_wrist(robot, path, side: str) -> np.ndarray:
    """``(n, 3)`` FK wrist minus shoulder in the robot's body frame (x forward, y left, z up), arm lengths."""
    problem = arm_problem(robot, side)
    q = np.asarray(path.q, float)[:, list(problem.joints)]
    pts = _fk_points(problem, q)[:, 2]
    for i in {0, len(q) // 2, len(q) - 1}:   # the compiled kinematics against Pinocchio's
        assert np.allclose(pts[i], problem.points(q[i])[2], atol=1e-9), "FK mismatch"
    return (pts - problem.shoulder) @ problem.axes / problem.length


def azimuth_change(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """``(n,)`` degrees, after minus before, wrapped to (-180, 180]."""
    z0, z1 = p0[:, 0] + 1j * p0[:, 1], p1[:, 0] + 1j * p1[:, 1]
    d = np.degrees(np.angle(z1 * np.conj(z0)))
    return np.where(d <= -180.0, d + 360.0, d)


def unclamped_scaling(w: np.ndarray, factor: float) -> np.ndarray:
    """Steps 1-5 of :func:`scale` (plane, projection, centroid, scaling, back projection), no reach clamp."""
    plane = fit_plane(w)
    h = plane.distances(w)
    proj = w - np.outer(h, plane.normal)
    c = shape_centroid(proj)
    return c + factor * (proj - c) + np.outer(h, plane.normal)


def in_plane_rms(points: np.ndarray, plane, centroid: np.ndarray, mask: np.ndarray) -> float:
    d = plane.project(points[mask]) - centroid
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def plane_and_centroid(points: np.ndarray):
    plane = fit_plane(points)
    return plane, shape_centroid(plane.project(points))


def arm_joint_rms(a, b, robot, side: str) -> tuple[float, float]:
    j = list(robot.limbs[f"{side}_arm"])
    d = np.degrees(np.asarray(a.q, float)[:, j] - np.asarray(b.q, float)[:, j])
    return float(np.sqrt(np.mean(d * d))), float(np.abs(d).max())


def constrained(path, robot, side: str, clearance: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(n,)`` bools: some arm joint at a position limit; at its speed limit; a control point
    against the keep-out (within the margin + KEEPOUT_BUFFER)."""
    j = list(robot.limbs[f"{side}_arm"])
    bound = np.asarray(path.bound)[:, j]
    limit = np.any(bound == BOUND_POSITION, axis=1)
    speed = np.any(bound == BOUND_VELOCITY, axis=1)
    if robot.keepout is None or side not in clearance:
        return limit, speed, np.zeros_like(limit)
    return limit, speed, clearance[side] < robot.keepout.margin + KEEPOUT_BUFFER


def causes(excluded: np.ndarray, pairs) -> tuple[float, float, float, float]:
    """Of the ``excluded`` frames: shares at a position limit, at a speed limit, against the keep-out,
    none of these (``pairs``: ``(missed, limit, speed, keepout)`` per path; a frame counts for the paths
    that miss there; the first three overlap)."""
    n = int(excluded.sum())
    if n == 0:
        return (np.nan,) * 4
    hits = [np.zeros_like(excluded) for _ in range(3)]
    for missed, *kinds in pairs:
        for h, k in zip(hits, kinds):
            h |= missed & k
    hits = [h & excluded for h in hits]
    other = excluded & ~(hits[0] | hits[1] | hits[2])
    return tuple(float(h.sum() / n) for h in (*hits, other))


def measure(path: Path, robot, args, cache) -> list[ArmResult]:
    demo = read_demo(path)
    t = normalize(demo)
    limbs = LIMBS
    n = t.n_frames
    a = np.radians(ANGLE_DEG)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KeepoutWarning)   # the keep-out table below says where
        p0 = solve(t, robot, limbs)
        plain = retarget(demo, robot, limbs, cache=cache)
        r = rotate(t, a, "z").targets
        pr = solve(r, robot, limbs)
        prr = solve(rotate(r, -a, "z").targets, robot, limbs)
        s = scale(t, FACTOR).targets
        ps = solve(s, robot, limbs)
        if args.run:
            rot_k = apply_edits(t, (Edit("rotate", a, "z"),), robot, limbs).targets
            sc_k = apply_edits(t, (Edit("scale", FACTOR),), robot, limbs).targets
            rt_k = apply_edits(t, (Edit("rotate", a, "z"), Edit("rotate", -a, "z")), robot, limbs).targets
            prr_run = solve(rt_k, robot, limbs)
            back_k = rotate(rot_k, -a, "z").targets      # the second rotate before it is kept clear
        # the same law on the clip at half size, where 1.5x mostly stays in reach
        half = scale(t, 0.5, quiet_below=0.0).targets
        ph = solve(half, robot, limbs)
        hs = scale(half, FACTOR).targets
        phs = solve(hs, robot, limbs)
    clear = {k: keepout_clearance(p, robot) for k, p in (("p0", p0), ("pr", pr), ("ps", ps))}
    exact = bool(np.array_equal(np.asarray(prr.q), np.asarray(p0.q)))
    out = []
    for side in SIDES:
        w = np.asarray(t.arms[side].wrist, float)
        extent = float(np.linalg.norm(w - w.mean(axis=0), axis=1).max())
        f0, f1, fs = fk_wrist(robot, p0, side), fk_wrist(robot, pr, side), fk_wrist(robot, ps, side)
        e0, e1, es = (np.asarray(p.wrist_error[side]) for p in (p0, pr, ps))
        c0, c1, cs = (constrained(p, robot, side, clear[k]) for p, k in ((p0, "p0"), (pr, "pr"), (ps, "ps")))

        # rotate
        wide = (np.hypot(f0[:, 0], f0[:, 1]) >= args.radius) & (np.hypot(f1[:, 0], f1[:, 1]) >= args.radius)
        miss0, miss1 = e0 > args.tol, e1 > args.tol
        reach = wide & ~miss0 & ~miss1
        d = azimuth_change(f0, f1)
        az = float(d[reach].mean()) if reach.any() else np.nan
        az_all = float(d[wide].mean()) if wide.any() else np.nan
        rot_causes = causes(~reach & (miss0 | miss1), ((miss0, *c0), (miss1, *c1)))

        # scale
        clamp = np.linalg.norm(np.asarray(s.arms[side].wrist) - unclamped_scaling(w, FACTOR), axis=1) > 1e-9
        misss = es > args.tol
        keep = ~clamp & ~miss0 & ~misss
        # the plane and centroid the edit scales about (of the targets; FK is in the same coordinates)
        plane0, cen0 = plane_and_centroid(w)
        planes, cens = plane_and_centroid(np.asarray(s.arms[side].wrist, float))
        if keep.any():
            base = in_plane_rms(f0, plane0, cen0, keep)
            ratio = in_plane_rms(fs, plane0, cen0, keep) / base
            refit = in_plane_rms(fs, planes, cens, keep) / base
        else:
            ratio = refit = np.nan
        sc_causes = causes(~clamp & (miss0 | misss), ((miss0, *c0), (misss, *cs)))

        # scale 1.5 of the half-size clip, about its own plane and centroid (as above)
        wh = np.asarray(half.arms[side].wrist, float)
        hclamp = np.linalg.norm(np.asarray(hs.arms[side].wrist) - unclamped_scaling(wh, FACTOR), axis=1) > 1e-9
        fh, fhs = fk_wrist(robot, ph, side), fk_wrist(robot, phs, side)
        hkeep = (~hclamp & (np.asarray(ph.wrist_error[side]) <= args.tol)
                 & (np.asarray(phs.wrist_error[side]) <= args.tol))
        if hkeep.sum() >= MIN_FRAMES:
            hp = plane_and_centroid(wh)
            h_ratio = in_plane_rms(fhs, *hp, hkeep) / in_plane_rms(fh, *hp, hkeep)
        else:
            h_ratio = np.nan

        # round trip
        rt_rms, rt_max = arm_joint_rms(prr, p0, robot, side)
        rt_plain, _ = arm_joint_rms(prr, plain, robot, side)
        if args.run:
            def held(kept, full):
                """Share of frames where the kept-clear targets differ from the full edit's."""
                return float(np.mean(np.linalg.norm(np.asarray(kept.arms[side].wrist)
                                                    - np.asarray(full.arms[side].wrist), axis=1) > 1e-12))
            held_rot, held_scale, held_back = held(rot_k, r), held(sc_k, s), held(rt_k, back_k)
            rt_run, _ = arm_joint_rms(prr_run, p0, robot, side)
        else:
            held_rot = held_scale = held_back = rt_run = np.nan
        out.append(ArmResult(
            clip=path.name, side=side, frames=n, extent=extent, moving=extent > args.still,
            az=az, az_all=az_all, az_n=int(reach.sum()), az_share=float(reach.mean()),
            az_excl=(float(np.mean(~wide)), float(np.mean(miss0)), float(np.mean(miss1))),
            ratio=ratio, refit=refit, sc_n=int(keep.sum()), sc_share=float(keep.mean()),
            sc_clamp=float(clamp.mean()), sc_excl=float(np.mean(misss)),
            rt_rms=rt_rms, rt_max=rt_max, rt_plain=rt_plain,
            held_rot=held_rot, held_scale=held_scale, held_back=held_back, rt_run=rt_run, rt_exact=exact,
            h_ratio=h_ratio, h_clamp=float(hclamp.mean()), h_share=float(hkeep.mean()),
            causes={"rotate": rot_causes, "scale": sc_causes}))
    return out


def _mark(ok: bool | None) -> str:
    return {True: " ", False: "!", None: "-"}[ok]


def _pct(x: float) -> str:
    return "   -" if not np.isfinite(x) else f"{100 * x:3.0f}%"


def _num(x: float, fmt: str) -> str:
    return format(x, fmt) if np.isfinite(x) else "-".rjust(len(format(0.0, fmt)))


def short(name: str) -> str:
    for p in ("dataset-1_", "dataset-2_"):
        name = name.removeprefix(p)
    return name.removesuffix("_normal_001.bvh").removesuffix("_001.bvh")


def print_table(rows: list[ArmResult]) -> None:
    print("rotate 30deg: mean azimuth change (deg) on the reachable frames, their share; all: every frame off "
          "the axis")
    print("scale 1.5: RMS in-plane distance from the centroid, after/before, on the unclamped frames, their share; "
          "clamp: share scale's reach clamp touched;")
    print("  refit: about the scaled targets' own plane and centroid; half: the clip at half size first, and the "
          "share it is measured on")
    print("round trip: joint RMS / max (deg) over the arm's joints vs IK of the original; plain: vs the plain "
          "retargeting ('=': the same number); '=' under rt: bit for bit")
    print("marks: '!' misses the target, '-' fewer than 10 frames to measure on, '~' still arm (not counted)")
    head = (f"{'clip':34s} {'arm':5s} {'n':>5s} | {'daz':>6s}  {'reach':>5s} {'all':>6s} | {'x1.5':>5s}  {'kept':>4s} "
            f"{'clamp':>5s} {'refit':>5s} {'half':>5s}{'kept':>5s} | {'rt':>7s}  {'max':>7s} {'plain':>5s}")
    print(head)
    print("-" * len(head))
    for x in rows:
        still = " " if x.moving else "~"
        plain = "=" if x.rt_plain == x.rt_rms else f"{x.rt_plain:5.2f}"
        rt = "=" if x.rt_exact else f"{x.rt_rms:7.1e}"
        mx = "=" if x.rt_exact else f"{x.rt_max:7.1e}"
        print(f"{short(x.clip):33s}{still} {x.side:5s} {x.frames:5d} | {_num(x.az, '6.2f')}{_mark(x.az_ok)} "
              f"{_pct(x.az_share):>5s} {_num(x.az_all, '6.2f')} | {_num(x.ratio, '5.3f')}{_mark(x.scale_ok)} "
              f"{_pct(x.sc_share)} {_pct(x.sc_clamp):>5s} {_num(x.refit, '5.3f')} {_num(x.h_ratio, '5.3f')} "
              f"{_pct(x.h_share)} | {rt:>7s}{_mark(x.rt_ok)} {mx:>7s} {plain:>5s}")


def print_exclusions(rows: list[ArmResult], run: bool) -> None:
    print()
    print("moving arms: why frames are excluded, shares of all frames: near the axis / original IK misses / "
          "rotated IK misses / scaled IK misses;")
    print("  of the frames an IK miss excludes (rotate, then scale): at a position limit / at a speed limit / "
          "against the keep-out / none (the first three overlap)")
    if run:
        print("  run (apply_edits, as mscript run): share of frames held back: rotate 30deg, scale 1.5, the "
              "rotate -30deg of the round trip; its joint RMS (deg)")
    kinds = f"{'lim':>4s} {'vel':>4s} {'ko':>4s} {'none':>4s}"
    head = f"{'clip':34s} {'arm':5s} | {'axis':>4s} {'ik0':>4s} {'ik r':>4s} {'ik s':>4s} | {kinds} | {kinds}"
    if run:
        head += f" | {'rot':>4s} {'sc':>4s} {'back':>4s} {'rt':>6s}"
    print(head)
    print("-" * len(head))
    for x in rows:
        if not x.moving:
            continue
        r, s = x.causes["rotate"], x.causes["scale"]
        line = (f"{short(x.clip):34s} {x.side:5s} | {_pct(x.az_excl[0])} {_pct(x.az_excl[1])} {_pct(x.az_excl[2])} "
                f"{_pct(x.sc_excl)} | {' '.join(map(_pct, r))} | {' '.join(map(_pct, s))}")
        if run:
            line += f" | {_pct(x.held_rot)} {_pct(x.held_scale)} {_pct(x.held_back)} {_num(x.rt_run, '6.2g')}"
        print(line)


def summary(rows: list[ArmResult]) -> None:
    moving = [x for x in rows if x.moving]
    clips_ = sorted({x.clip for x in moving})
    print()
    print(f"{len({x.clip for x in rows})} clips, {len(clips_)} with a moving arm, {len(moving)} moving arms "
          f"({len(rows) - len(moving)} still arms not counted)")
    for name, key, target in (("rotate 30deg", "az_ok", "mean azimuth change 30 +/- 3 deg on reachable frames"),
                              ("scale 1.5", "scale_ok", "ratio 1.5 +/- 10% where nothing clamps"),
                              ("rotate 30deg rotate -30deg", "rt_ok", "joint RMS <= 1 deg")):
        oks = [getattr(x, key) for x in moving]
        meet = sum(o is True for o in oks)
        miss = [x for x, o in zip(moving, oks) if o is False]
        na = [x for x, o in zip(moving, oks) if o is None]
        clip_ok = sum(all(getattr(x, key) is not False for x in moving if x.clip == c)
                      and any(getattr(x, key) is True for x in moving if x.clip == c) for c in clips_)
        verdict = "PASS" if not miss else "MISS"
        text = (f"{verdict} {name}: {target}: {meet}/{len(moving)} moving arms, {clip_ok}/{len(clips_)} clips "
                f"(every measurable arm meets it)" if not miss else
                f"{verdict} {name}: {target}: {meet}/{len(moving)} moving arms, {clip_ok}/{len(clips_)} clips; "
                f"missed: " + ", ".join(f"{short(x.clip)} {x.side}" for x in miss))
        if na:
            text += f"; not measurable (< {MIN_FRAMES} frames): " + ", ".join(
                f"{short(x.clip)} {x.side}" for x in na)
        print(text)
    h = [x.half_ok for x in moving]
    print(f"info  scale 1.5 of the half-size clip: {sum(o is True for o in h)}/{len(moving)} moving arms within "
          f"1.5 +/- 10%" + "".join(f"; missed: {short(x.clip)} {x.side} {x.h_ratio:.3f}"
                                    for x, o in zip(moving, h) if o is False)
          + f"; {sum(o is None for o in h)} not measurable")
    if moving and np.isfinite(moving[0].rt_run):
        worst = max(moving, key=lambda x: x.rt_run)
        over = [x for x in moving if x.rt_run > RT_TOL_DEG]
        print(f"info  run round trip (apply_edits, rotate 30deg rotate -30deg): {len(moving) - len(over)}/"
              f"{len(moving)} moving arms <= 1 deg RMS, worst {worst.rt_run:.2f} deg ({short(worst.clip)} "
              f"{worst.side}, rotate held back on {100 * worst.held_rot:.0f}% of its frames)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--tol", type=float, default=0.05, help="wrist tracking error bound, fraction of the arm length")
    ap.add_argument("--radius", type=float, default=0.2,
                    help="least distance from the shoulder's vertical axis, arm lengths")
    ap.add_argument("--still", type=float, default=0.15,
                    help="arms whose wrist target stays within this of its mean (arm lengths) are still")
    ap.add_argument("--bvh-only", action="store_true", help="only the 18 BVH clips (as bench_keyframes.py)")
    ap.add_argument("--no-run", dest="run", action="store_false", help="skip the apply_edits columns")
    ap.add_argument("--cache", default=None, help="retarget cache folder (default: the user cache)")
    ap.add_argument("--no-cache", action="store_true", help="compute the plain retargeting afresh")
    ap.add_argument("--clips", default="", help="only clips whose name contains this")
    args = ap.parse_args(argv)
    robot = load_robot(args.robot)
    cache = None if args.no_cache else (Cache(Path(args.cache)) if args.cache else Cache.default())
    todo = [c for c in clips(args.bvh_only) if args.clips in c.name]
    if not todo:
        print(f"no clips under {DEMOS}", file=sys.stderr)
        return 0
    print(f"robot {robot.name}, {len(todo)} clips, limbs {'+'.join(LIMBS)}, tol {args.tol:.0%} of the arm, "
          f"radius {args.radius} arm, still < {args.still} arm")
    t0 = time.perf_counter()
    rows = []
    for clip in todo:
        rows.extend(measure(clip, robot, args, cache))
    elapsed = time.perf_counter() - t0
    print_table(rows)
    print_exclusions(rows, args.run)
    summary(rows)
    print(f"({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
