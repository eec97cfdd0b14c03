#!/usr/bin/env python3
"""Author the human demonstrations that ship with mscript (``library/demos/*.bvh``).

The example scripts of the language (``welcome.motion``, ``boxing.motion``,
``dance.motion``, ...) name demonstrations such as ``demos/wave.bvh``.  The real
motion-capture clips the project is developed against cannot be redistributed
freely, so the bundled demos are *authored* here: a human skeleton is posed
through key poses with natural (minimum-jerk) timing, the arms are solved with
analytic two-bone inverse kinematics every frame, and the result is written as
BVH.  The script is deterministic: running it again writes byte-identical files.

Usage::

    python tools/author_demos.py                 # BVH files + pictures
    python tools/author_demos.py --no-plots      # BVH files only
    python tools/author_demos.py --out DIR       # write the BVH files elsewhere

Conventions of the written BVH files (see ``docs/bundled_demos.md``):

* CMU / MotionBuilder joint names (``Hips``, ``Spine``, ``Spine1``, ``Neck``,
  ``Head``, ``LeftShoulder`` = clavicle, ``LeftArm`` = upper arm at the shoulder
  joint, ``LeftForeArm`` at the elbow, ``LeftHand`` at the wrist, legs
  ``LeftUpLeg``/``LeftLeg``/``LeftFoot``/``LeftToeBase``; same for ``Right*``).
* centimetres, Y up, the character faces +Z, its left side is +X.
* rest pose (all rotations zero) is a T-pose: arms along +-X, palms down.
* ``Hips`` has 6 channels ``Xposition Yposition Zposition Zrotation Xrotation
  Yrotation``, all other joints 3 channels ``Zrotation Xrotation Yrotation``.
  The Hips OFFSET is zero, so its position channels are its world position
  whether a reader adds them to the OFFSET or replaces it.
* Euler angles in degrees, intrinsic in the listed order: the local rotation is
  ``R = Rz(z) @ Rx(x) @ Ry(y)``; a joint's world rotation is
  ``R_parent_world @ R`` and its world position is
  ``p_parent + R_parent_world @ OFFSET``.

The generator only needs numpy; matplotlib is imported for the pictures only.
"""

from __future__ import annotations

import argparse
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEMO_DIR = ROOT / "library" / "demos"
IMG_DIR = ROOT / "docs" / "img" / "demos"

FPS = 30
FRAME_TIME = 1.0 / FPS

# --------------------------------------------------------------------------------------
# Skeleton (centimetres).  Adult of about 170 cm: shoulder joints at 139 cm, 37 cm
# apart; upper arm 28 cm, forearm 25 cm, hand 8 cm; thigh 42 cm, shin 40 cm.
# --------------------------------------------------------------------------------------

UPPER_ARM, FOREARM, HAND = 28.0, 25.0, 8.0
THIGH, SHIN = 42.0, 40.0

#: (name, parent, OFFSET, End Site offset or None), in BVH depth-first order.
SKELETON: tuple = (
    ("Hips", None, (0.0, 0.0, 0.0), None),
    ("LeftUpLeg", "Hips", (9.0, -5.0, 0.0), None),
    ("LeftLeg", "LeftUpLeg", (0.0, -THIGH, 0.0), None),
    ("LeftFoot", "LeftLeg", (0.0, -SHIN, 0.0), None),
    ("LeftToeBase", "LeftFoot", (0.0, -6.0, 13.0), (0.0, 0.0, 6.0)),
    ("RightUpLeg", "Hips", (-9.0, -5.0, 0.0), None),
    ("RightLeg", "RightUpLeg", (0.0, -THIGH, 0.0), None),
    ("RightFoot", "RightLeg", (0.0, -SHIN, 0.0), None),
    ("RightToeBase", "RightFoot", (0.0, -6.0, 13.0), (0.0, 0.0, 6.0)),
    ("Spine", "Hips", (0.0, 12.0, 0.0), None),
    ("Spine1", "Spine", (0.0, 15.0, 0.0), None),
    ("Neck", "Spine1", (0.0, 22.0, 0.0), None),
    ("Head", "Neck", (0.0, 10.0, 0.0), (0.0, 16.0, 0.0)),
    ("LeftShoulder", "Spine1", (2.0, 18.0, 0.0), None),
    ("LeftArm", "LeftShoulder", (16.0, 0.0, 0.0), None),
    ("LeftForeArm", "LeftArm", (UPPER_ARM, 0.0, 0.0), None),
    ("LeftHand", "LeftForeArm", (FOREARM, 0.0, 0.0), (HAND, 0.0, 0.0)),
    ("RightShoulder", "Spine1", (-2.0, 18.0, 0.0), None),
    ("RightArm", "RightShoulder", (-16.0, 0.0, 0.0), None),
    ("RightForeArm", "RightArm", (-UPPER_ARM, 0.0, 0.0), None),
    ("RightHand", "RightForeArm", (-FOREARM, 0.0, 0.0), (-HAND, 0.0, 0.0)),
)
NAMES = tuple(j[0] for j in SKELETON)
INDEX = {n: i for i, n in enumerate(NAMES)}
PARENT = tuple(INDEX[j[1]] if j[1] else -1 for j in SKELETON)
OFFSET = np.array([j[2] for j in SKELETON], float)
END_SITE = {INDEX[j[0]]: np.array(j[3], float) for j in SKELETON if j[3] is not None}
N_CHANNELS = 6 + 3 * (len(SKELETON) - 1)

STAND_HIPS_Y = 93.5  # hip joints at 88.5 cm, ankles at 8 cm: knees just off straight
ANKLE_Y = 8.0


# --------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------

def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zxy(zxy_deg) -> np.ndarray:
    """``Rz(z) @ Rx(x) @ Ry(y)`` from degrees, the BVH ``Zrotation Xrotation Yrotation``."""
    z, x, y = np.radians(np.asarray(zxy_deg, float))
    return rot_z(z) @ rot_x(x) @ rot_y(y)


def zxy_from_matrix(r: np.ndarray) -> np.ndarray:
    """Principal ``(z, x, y)`` radians with ``R = Rz Rx Ry`` and ``x`` in [-90, 90] degrees."""
    x = math.asin(max(-1.0, min(1.0, r[2, 1])))
    z = math.atan2(-r[0, 1], r[1, 1])
    y = math.atan2(-r[2, 0], r[2, 2])
    return np.array([z, x, y])


def continuous_zxy(mats: np.ndarray) -> np.ndarray:
    """Euler ``(z, x, y)`` degrees for a sequence of rotations, continuous in time.

    Every rotation has two ZXY triples, ``(z, x, y)`` and ``(z+180, 180-x, y+180)``,
    each defined modulo 360 degrees.  Frame 0 takes the principal one; every later
    frame takes the representative nearest to the previous frame, so the curves have
    no 360-degree wraps or flips (which matter to anyone filtering the angles).
    """
    out = np.zeros((len(mats), 3))
    prev = None
    for i, r in enumerate(mats):
        a = zxy_from_matrix(r)
        cands = (a, np.array([a[0] + math.pi, math.pi - a[1], a[2] + math.pi]))
        if prev is None:
            best = a
        else:
            best, best_d = None, None
            for c in cands:
                c = prev + (c - prev + math.pi) % (2 * math.pi) - math.pi
                d = float(np.sum((c - prev) ** 2))
                if best_d is None or d < best_d:
                    best, best_d = c, d
        out[i] = best
        prev = best
    return np.degrees(out)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# --------------------------------------------------------------------------------------
# Timing: key poses with minimum-jerk or shape-preserving cubic interpolation
# --------------------------------------------------------------------------------------

def minjerk(s):
    """Minimum-jerk easing 0 -> 1 (zero velocity and acceleration at both ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def smooth_progress(n: int, ramp: float = 0.18) -> np.ndarray:
    """Progress 0 -> 1 over ``n`` samples, cruising at constant speed, easing in/out smoothly."""
    tau = np.linspace(0.0, 1.0, n)
    up = minjerk(tau / ramp) if ramp > 0 else np.ones(n)
    down = minjerk((1.0 - tau) / ramp) if ramp > 0 else np.ones(n)
    vel = np.minimum(up, down) + 1e-9
    p = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]))])
    return p / p[-1]


def _interp_keys(times: np.ndarray, kt: np.ndarray, kv: np.ndarray, mode: str) -> np.ndarray:
    out = np.empty((len(times),) + kv.shape[1:])
    idx = np.clip(np.searchsorted(kt, times, side="right") - 1, 0, len(kt) - 2)
    t0, t1 = kt[idx], kt[idx + 1]
    span = np.where(t1 > t0, t1 - t0, 1.0)
    s = np.clip((times - t0) / span, 0.0, 1.0)
    v0, v1 = kv[idx], kv[idx + 1]
    shape = (-1,) + (1,) * (kv.ndim - 1)
    if mode == "mj":
        w = minjerk(s).reshape(shape)
        out[:] = v0 + (v1 - v0) * w
        return out
    # "cr": cubic Hermite through the keys; tangents from neighbouring secants,
    # zero where a component has an extremum or a hold (no overshoot, keys are stops
    # only where the motion reverses).
    n = len(kt)
    sec = np.diff(kv, axis=0) / np.diff(kt).reshape(shape)
    tan = np.zeros_like(kv)
    for i in range(1, n - 1):
        a, b = sec[i - 1], sec[i]
        m = (a * (kt[i + 1] - kt[i]) + b * (kt[i] - kt[i - 1])) / (kt[i + 1] - kt[i - 1])
        m = np.where(a * b > 0, m, 0.0)
        lim = 3.0 * np.minimum(np.abs(a), np.abs(b))
        tan[i] = np.clip(m, -lim, lim)
    h = (t1 - t0).reshape(shape)
    s = s.reshape(shape)
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    out[:] = h00 * v0 + h10 * h * tan[idx] + h01 * v1 + h11 * h * tan[idx + 1]
    return out


class Timeline:
    """Named key tracks advanced together: ``to(dur, track=value, ...)`` moves the
    named tracks to new values over ``dur`` seconds while the others hold."""

    def __init__(self, modes: dict | None = None, **initial):
        self.t = 0.0
        self.keys = {k: [(0.0, np.asarray(v, float))] for k, v in initial.items()}
        self.modes = modes or {}

    def to(self, dur: float, **vals) -> "Timeline":
        unknown = set(vals) - set(self.keys)
        if unknown:
            raise KeyError(f"unknown tracks {sorted(unknown)}")
        self.t += float(dur)
        for k, ks in self.keys.items():
            v = np.asarray(vals[k], float) if k in vals else ks[-1][1]
            ks.append((self.t, v))
        return self

    def hold(self, dur: float) -> "Timeline":
        return self.to(dur)

    def sample(self, times: np.ndarray, shift: dict | None = None) -> dict:
        shift = shift or {}
        out = {}
        for k, ks in self.keys.items():
            kt = np.array([t for t, _ in ks])
            kv = np.array([v for _, v in ks])
            out[k] = _interp_keys(times - shift.get(k, 0.0), kt, kv, self.modes.get(k, "mj"))
        return out


def smooth_noise(times: np.ndarray, rng: np.random.Generator, dims: int, amp: float,
                 freqs=(0.21, 0.37, 0.58, 0.83)) -> np.ndarray:
    """Small band-limited wobble (sum of sines with seeded phases), ``(n, dims)``."""
    out = np.zeros((len(times), dims))
    for f in freqs:
        ph = rng.uniform(0.0, 2 * math.pi, dims)
        a = rng.uniform(0.5, 1.0, dims) / len(freqs)
        out += a * np.sin(2 * math.pi * f * times[:, None] + ph)
    return amp * out


def window(times, t0, t1, ramp):
    """1 inside [t0, t1], 0 outside, smooth min-jerk ramps of ``ramp`` s inside the edges."""
    return minjerk((times - t0) / ramp) * minjerk((t1 - times) / ramp)


# --------------------------------------------------------------------------------------
# The plan of a demo: what the body should do, frame by frame
# --------------------------------------------------------------------------------------

#: Arm poses in "outward" shoulder coordinates (cm, relative to the shoulder joint in
#: its rest place on the chest): x outward (+X for the left arm, -X for the right),
#: y up, z forward.  "pole" is where the elbow points (IK swivel), "palm" the palm
#: normal.  The same numbers give mirror-symmetric poses for the two arms.
REST = dict(w=(5.0, -50.5, 7.0), pole=(0.25, 0.0, -1.0), palm=(-1.0, 0.0, 0.15))


@dataclass
class Plan:
    name: str
    times: np.ndarray
    description: str
    # per side "L"/"R": wrist target, elbow pole, palm normal (outward coords), hand (dev, flex) deg
    arm: dict = field(default_factory=dict)
    arm_frame: str = "chest"          # "chest": poses move with the torso; "world": world-aligned
    hips_pos: np.ndarray | None = None  # (n, 3) world cm
    hips_rot: np.ndarray | None = None  # (n, 3) z, x, y deg
    torso: np.ndarray | None = None     # (n, 3) roll (z), lean (x, + = forward), yaw (y, + = turn left) deg
    neck: np.ndarray | None = None      # (n, 3) z, x, y deg (split between Neck and Head)
    gaze: float = 0.0                   # 0..1: how much the head turns back against torso yaw
    ankles: dict = field(default_factory=dict)  # side -> (3,) world cm
    foot_yaw: dict = field(default_factory=dict)  # side -> deg
    windows: dict = field(default_factory=dict)  # name -> (t0, t1) seconds, documented phases

    @property
    def n(self) -> int:
        return len(self.times)


def new_plan(name: str, duration: float, description: str) -> Plan:
    n = int(round(duration * FPS)) + 1
    t = np.arange(n) / FPS
    p = Plan(name=name, times=t, description=description)
    p.hips_pos = np.tile([0.0, STAND_HIPS_Y, 0.0], (n, 1))
    p.hips_rot = np.zeros((n, 3))
    p.torso = np.zeros((n, 3))
    p.neck = np.zeros((n, 3))
    p.ankles = {"L": np.array([10.0, ANKLE_Y, 0.0]), "R": np.array([-10.0, ANKLE_Y, 0.0])}
    p.foot_yaw = {"L": 8.0, "R": -8.0}
    for side in "LR":
        p.arm[side] = dict(
            w=np.tile(REST["w"], (n, 1)), pole=np.tile(REST["pole"], (n, 1)),
            palm=np.tile(REST["palm"], (n, 1)), hand=np.zeros((n, 2)))
    return p


def add_life(p: Plan, seed: int, breath: float = 1.0, sway: float = 1.0, arm_noise: float = 0.35):
    """Breathing, a slow weight shift and a little arm wobble, so nothing is frozen."""
    rng = np.random.default_rng(seed)
    t = p.times
    f_b = 0.26  # ~16 breaths per minute
    ph = rng.uniform(0, 2 * math.pi)
    p.torso[:, 1] += breath * 0.9 * np.sin(2 * math.pi * f_b * t + ph)
    p.hips_pos[:, 1] += breath * 0.25 * np.sin(2 * math.pi * f_b * t + ph + 1.0)
    p.hips_pos[:, 0] += sway * smooth_noise(t, rng, 1, 1.2, freqs=(0.11, 0.17))[:, 0]
    p.hips_pos[:, 2] += sway * smooth_noise(t, rng, 1, 0.6, freqs=(0.13, 0.23))[:, 0]
    p.torso[:, 0] += sway * smooth_noise(t, rng, 1, 0.8, freqs=(0.12, 0.19))[:, 0]
    p.neck += smooth_noise(t, rng, 3, 1.5, freqs=(0.15, 0.31))
    for side in "LR":
        p.arm[side]["w"] = p.arm[side]["w"] + smooth_noise(t, rng, 3, arm_noise)


def put_arm(p: Plan, side: str, s: dict, prefix: str):
    """Copy sampled timeline tracks ``<prefix>w``, ``<prefix>pole``, ... into the plan."""
    for k in ("w", "pole", "palm", "hand"):
        if prefix + k in s:
            p.arm[side][k] = s[prefix + k]


# --------------------------------------------------------------------------------------
# Solving the plan: two-bone IK and forward kinematics
# --------------------------------------------------------------------------------------

def two_bone(root, target, l1, l2, pole, fallback=None):
    """Analytic two-bone IK.  Returns (middle joint, first bone dir, bend dir, reach ok).

    The middle joint (elbow/knee) lies in the plane of root->target and ``pole``, on the
    pole side.  The bend direction is the unit vector, perpendicular to the first
    bone, toward which the second bone turns.
    """
    v = target - root
    d0 = float(np.linalg.norm(v))
    u = v / d0
    d = min(max(d0, abs(l1 - l2) + 1e-3), 0.9995 * (l1 + l2))
    n = pole - np.dot(pole, u) * u
    if fallback is not None and np.linalg.norm(n) < 0.4:
        # the pole points almost along root->target: the swivel is ill-defined, so
        # blend in a fallback pole (continuously) before normalising
        fb = fallback - np.dot(fallback, u) * u
        n = n + (0.4 - np.linalg.norm(n)) / 0.4 * fb / np.linalg.norm(fb)
    n = n / np.linalg.norm(n)
    ca = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d)
    a = math.acos(max(-1.0, min(1.0, ca)))
    x1 = math.cos(a) * u + math.sin(a) * n
    bend = math.sin(a) * u - math.cos(a) * n
    return root + l1 * x1, x1, bend, abs(d - d0) < 1e-6


ARM_FALLBACK_POLE = (0.3, -1.0, -0.4)
KEEP_OUT = 26.0


def keep_out(w: np.ndarray) -> np.ndarray:
    """Wrist targets closer than ``KEEP_OUT`` cm to the shoulder are pushed forward
    (smoothly, C1): a hand travelling past the shoulder goes in front of it, as people
    do, instead of folding the arm through itself."""
    r = float(np.linalg.norm(w))
    if r >= KEEP_OUT:
        return w
    return w + np.array([0.0, 0.0, 2.0 * (KEEP_OUT - r) ** 2 / KEEP_OUT])


def solve(p: Plan) -> dict:
    """Turn a plan into BVH channels.  Returns channels (n, N_CHANNELS) and the
    intended world wrist targets (cm) of both arms."""
    n = p.n
    J = len(SKELETON)
    rot_local = np.zeros((n, J, 3, 3))
    rot_local[:] = np.eye(3)
    targets = {s: np.zeros((n, 3)) for s in "LR"}
    hand_tw = {s: np.zeros((n, 2)) for s in "LR"}
    unreachable = 0
    for f in range(n):
        R = [None] * J
        P = [None] * J

        def place(j, rl):
            rot_local[f, j] = rl
            pj = PARENT[j]
            if pj < 0:
                R[j], P[j] = rl, p.hips_pos[f].copy()
            else:
                R[j] = R[pj] @ rl
                P[j] = P[pj] + R[pj] @ OFFSET[j]

        # torso
        place(INDEX["Hips"], euler_zxy(p.hips_rot[f]))
        roll, lean, yaw = p.torso[f]
        place(INDEX["Spine"], euler_zxy((roll * 0.5, lean * 0.45, yaw * 0.45)))
        place(INDEX["Spine1"], euler_zxy((roll * 0.5, lean * 0.55, yaw * 0.55)))
        turn = p.hips_rot[f, 2] + yaw
        nz, nx, ny = p.neck[f]
        ny = ny - p.gaze * turn
        place(INDEX["Neck"], euler_zxy((nz * 0.4, nx * 0.4, ny * 0.4)))
        place(INDEX["Head"], euler_zxy((nz * 0.6, nx * 0.6, ny * 0.6)))
        chest = INDEX["Spine1"]
        Rc = R[chest]
        # arms
        for side, sgn, pre in (("L", 1.0, "Left"), ("R", -1.0, "Right")):
            a = p.arm[side]
            M = np.diag([sgn, 1.0, 1.0])
            frame = Rc if p.arm_frame == "chest" else np.eye(3)
            t_out = keep_out(np.asarray(a["w"][f], float))
            jc, ja, jf, jh = (INDEX[pre + s] for s in ("Shoulder", "Arm", "ForeArm", "Hand"))
            p_clav = P[chest] + Rc @ OFFSET[jc]
            s_rest = p_clav + Rc @ OFFSET[ja]
            W = s_rest + frame @ (M @ t_out)
            targets[side][f] = W
            # clavicle: lift with arm elevation, protract when reaching forward
            dl = (Rc.T @ (W - s_rest)) * np.array([sgn, 1.0, 1.0])
            dl = dl / np.linalg.norm(dl)
            elev = 11.0 * float(minjerk((dl[1] + 0.1) / 1.0))
            prot = 7.0 * float(minjerk(dl[2] / 0.9))
            place(jc, euler_zxy((sgn * elev, 0.0, -sgn * prot)))
            place(ja, np.eye(3))  # provisional, to get the shoulder position
            S = P[ja]
            pole_w = frame @ (M @ _unit(a["pole"][f]))
            E, xu, bend, ok = two_bone(S, W, UPPER_ARM, FOREARM, pole_w,
                                       fallback=Rc @ (M @ _unit(ARM_FALLBACK_POLE)))
            unreachable += not ok
            c0 = sgn * xu
            Ru = np.column_stack([c0, np.cross(bend, c0), bend])
            place(ja, R[jc].T @ Ru)
            xf = (W - E) / np.linalg.norm(W - E)
            theta = math.atan2(float(np.dot(xf, bend)), float(np.dot(xf, xu)))
            place(jf, rot_y(-sgn * theta))
            # hand: twist so the palm faces the planned direction (solved after the loop)
            Rf = R[jf]
            palm = frame @ (M @ _unit(a["palm"][f]))
            pp = palm - np.dot(palm, xf) * xf
            hand_tw[side][f] = (-float(np.dot(pp, Rf[:, 1])), -float(np.dot(pp, Rf[:, 2])))
            place(jh, np.eye(3))
        # legs: feet planted, knees forward
        Rh = R[INDEX["Hips"]]
        for side, sgn, pre in (("L", 1.0, "Left"), ("R", -1.0, "Right")):
            ju, jl, jfo, jt = (INDEX[pre + s] for s in ("UpLeg", "Leg", "Foot", "ToeBase"))
            place(ju, np.eye(3))
            H = P[ju]
            A = np.asarray(p.ankles[side], float)
            fy = math.radians(p.foot_yaw[side])
            pole_w = Rh @ _unit((sgn * 0.12, 0.0, 1.0))
            pole_w = rot_y(fy * 0.5) @ pole_w
            K, xt, bend, ok = two_bone(H, A, THIGH, SHIN, pole_w)
            unreachable += not ok
            Rt = np.column_stack([np.cross(-xt, -bend), -xt, -bend])
            place(ju, Rh.T @ Rt)
            xs = (A - K) / np.linalg.norm(A - K)
            theta = math.atan2(float(np.dot(xs, bend)), float(np.dot(xs, xt)))
            place(jl, rot_x(theta))
            place(jfo, R[jl].T @ rot_y(fy))
            place(jt, np.eye(3))
    if unreachable:
        raise ValueError(f"{p.name}: {unreachable} unreachable IK targets")
    for side, sgn, pre in (("L", 1.0, "Left"), ("R", -1.0, "Right")):
        tau = hand_twist(hand_tw[side])
        dev = np.radians(p.arm[side]["hand"][:, 0])
        flex = np.radians(p.arm[side]["hand"][:, 1])
        jh = INDEX[pre + "Hand"]
        for f in range(n):
            rot_local[f, jh] = rot_x(tau[f]) @ rot_y(sgn * dev[f]) @ rot_z(sgn * flex[f])
    ch = np.zeros((n, N_CHANNELS))
    ch[:, 0:3] = p.hips_pos
    col = 3
    for j in range(J):
        if j == INDEX["Hips"]:
            ch[:, 3:6] = p.hips_rot
        else:
            ch[:, col:col + 3] = continuous_zxy(rot_local[:, j])
        col += 3
    return dict(channels=ch, targets=targets)


def hand_twist(cs: np.ndarray, sigma: float = 1.5, weak: float = 0.45) -> np.ndarray:
    """Twist angles (radians) from per-frame (cos, sin) palm projections.

    The projection is weak where the planned palm normal points along the forearm, and
    its angle is meaningless there.  Weak frames are filled in by interpolating the
    (unwrapped) angle of their confident neighbours, taking the shorter way round, and
    the result is lightly smoothed, so the hand never spins."""
    conf = np.hypot(cs[:, 0], cs[:, 1])
    raw = np.arctan2(cs[:, 1], cs[:, 0])
    good = np.nonzero(conf > weak)[0]
    if len(good) == 0:
        return np.zeros(len(cs))
    tau = np.interp(np.arange(len(cs)), good, np.unwrap(raw[good]))
    k = np.arange(-int(4 * sigma), int(4 * sigma) + 1)
    g = np.exp(-0.5 * (k / sigma) ** 2)
    g /= g.sum()
    return np.convolve(np.pad(tau, len(k) // 2, mode="edge"), g, mode="valid")


def forward_kinematics(channels: np.ndarray) -> tuple[np.ndarray, dict]:
    """World joint positions (n, J, 3) cm and End Site positions {joint: (n, 3)}."""
    n = len(channels)
    J = len(SKELETON)
    pos = np.zeros((n, J, 3))
    ends = {j: np.zeros((n, 3)) for j in END_SITE}
    for f in range(n):
        R = [None] * J
        for j in range(J):
            rl = euler_zxy(channels[f, 3 + 3 * j: 6 + 3 * j])
            if PARENT[j] < 0:
                R[j], pos[f, j] = rl, channels[f, 0:3]
            else:
                R[j] = R[PARENT[j]] @ rl
                pos[f, j] = pos[f, PARENT[j]] + R[PARENT[j]] @ OFFSET[j]
            if j in END_SITE:
                ends[j][f] = pos[f, j] + R[j] @ END_SITE[j]
    return pos, ends


# --------------------------------------------------------------------------------------
# BVH text
# --------------------------------------------------------------------------------------

def _num(v: float) -> str:
    s = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def bvh_text(channels: np.ndarray) -> str:
    lines = ["HIERARCHY"]
    children = {j: [c for c in range(len(SKELETON)) if PARENT[c] == j] for j in range(len(SKELETON))}

    def emit(j, depth):
        ind = "\t" * depth
        kw = "ROOT" if PARENT[j] < 0 else "JOINT"
        lines.append(f"{ind}{kw} {NAMES[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET " + " ".join(f"{v:.4f}" for v in OFFSET[j]))
        if PARENT[j] < 0:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children[j]:
            emit(c, depth + 1)
        if j in END_SITE:
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t{{")
            lines.append(f"{ind}\t\tOFFSET " + " ".join(f"{v:.4f}" for v in END_SITE[j]))
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    emit(0, 0)
    # The writer emits joints depth-first in SKELETON order; check that this is the
    # channel order used everywhere else.
    order = [ln.split()[1] for ln in lines if ln.strip().startswith(("ROOT", "JOINT"))]
    assert tuple(order) == NAMES, order
    lines.append("MOTION")
    lines.append(f"Frames: {len(channels)}")
    lines.append(f"Frame Time: {FRAME_TIME:.7f}")
    rounded = np.round(channels, 4) + 0.0
    for row in rounded:
        lines.append(" ".join(_num(v) for v in row))
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# The demos
# --------------------------------------------------------------------------------------

def arm_timeline(modes=None, **extra) -> Timeline:
    init = dict(Lw=REST["w"], Lpole=REST["pole"], Lpalm=REST["palm"], Lhand=(0.0, 0.0),
                Rw=REST["w"], Rpole=REST["pole"], Rpalm=REST["palm"], Rhand=(0.0, 0.0),
                torso=(0.0, 0.0, 0.0), neck=(0.0, 0.0, 0.0), hips=(0.0, 0.0, 0.0),
                hipsrot=(0.0, 0.0, 0.0))
    init.update(extra)
    return Timeline(modes=modes, **init)


def apply_timeline(p: Plan, s: dict):
    put_arm(p, "L", s, "L")
    put_arm(p, "R", s, "R")
    p.torso = p.torso + s["torso"]
    p.neck = p.neck + s["neck"]
    p.hips_pos = p.hips_pos + s["hips"]
    p.hips_rot = p.hips_rot + s["hipsrot"]


def demo_raise_left() -> Plan:
    p = new_plan("raise_left", 2.2, "Left arm raised from the side up to head height "
                 "(hand in front of/beside the head, palm forward) and held; right arm at rest.")
    side = dict(w=(41.0, -22.0, 10.0), pole=(0.2, -1.0, -0.6), palm=(0.0, -1.0, 0.2))
    up = dict(w=(24.0, 22.0, 19.0), pole=(0.6, -0.8, 0.1), palm=(0.1, 0.0, 1.0))
    tl = arm_timeline(modes={"Lw": "cr", "Lpole": "cr", "Lpalm": "cr"})
    tl.hold(0.35)
    tl.to(0.5, Lw=side["w"], Lpole=side["pole"], Lpalm=side["palm"], torso=(-1.5, 0.0, 0.0))
    tl.to(0.6, Lw=up["w"], Lpole=up["pole"], Lpalm=up["palm"], torso=(-2.0, -0.5, 0.0),
          neck=(0.0, -2.0, 3.0))
    tl.hold(0.75)
    apply_timeline(p, tl.sample(p.times))
    p.windows = {"raise": (0.35, 1.45), "held": (1.45, 2.2)}
    add_life(p, 101)
    return p


WAVE_T0, WAVE_T1, WAVE_HZ, WAVE_AMP = 0.95, 4.15, 1.25, 24.0


def demo_wave() -> Plan:
    p = new_plan("wave", 4.6, "Left hand raised to head height (0.25-0.95 s), then waving: the "
                 "forearm swings side to side about the elbow, 4 cycles (0.95-4.15 s), then held.")
    t = p.times
    elbow = UPPER_ARM * _unit((0.82, -0.30, 0.50))
    fore_up = _unit((0.05, 1.0, 0.12))
    side_dir = _unit(np.array([1.0, 0.0, 0.0]) - fore_up[0] * fore_up)
    centre = elbow + FOREARM * fore_up
    w_perp = elbow - np.dot(elbow, _unit(centre)) * _unit(centre)
    tl = arm_timeline(modes={"Lw": "cr", "Lpole": "cr", "Lpalm": "cr"})
    tl.hold(0.25)
    tl.to(0.35, Lw=(27.0, -27.0, 20.0), Lpole=(0.4, -1.0, -0.5), Lpalm=(-0.4, 0.0, 1.0),
          torso=(-0.8, 0.0, 0.0))
    tl.to(0.35, Lw=centre, Lpole=w_perp, Lpalm=(0.0, 0.0, 1.0), torso=(-1.5, 0.0, 0.0),
          neck=(0.0, -2.0, 2.0))
    tl.hold(4.6 - tl.t)
    s = tl.sample(t)
    env = window(t, WAVE_T0, WAVE_T1, 0.3)
    phase = 2 * math.pi * WAVE_HZ * (t - WAVE_T0)
    phi = np.radians(WAVE_AMP) * env * np.sin(phase)
    waving = t >= WAVE_T0
    for f in np.nonzero(waving)[0]:
        w = elbow + FOREARM * (math.cos(phi[f]) * fore_up + math.sin(phi[f]) * side_dir)
        s["Lw"][f] = w
        s["Lpole"][f] = elbow - np.dot(elbow, _unit(w)) * _unit(w)
    s["Lhand"][:, 0] = 14.0 * env * np.sin(phase - 0.7)  # the hand lags the forearm
    s["torso"][:, 0] += -1.0 * env * np.sin(phase)  # a little body sway with it
    apply_timeline(p, s)
    p.windows = {"raise": (0.25, WAVE_T0), "waving": (WAVE_T0, WAVE_T1), "held": (WAVE_T1, 4.6)}
    add_life(p, 102, arm_noise=0.25)
    return p


def demo_handshake() -> Plan:
    p = new_plan("handshake", 3.1, "Right arm extends forward at waist-chest height as to shake "
                 "a hand (0.3-1.1 s), holds, shakes up and down 3 times (1.4-2.6 s), holds.")
    t = p.times
    ext = dict(w=(-4.0, -30.0, 40.0), pole=(0.35, -1.0, -0.3), palm=(-1.0, 0.15, 0.0))
    tl = arm_timeline()
    tl.hold(0.3)
    tl.to(0.8, Rw=ext["w"], Rpole=ext["pole"], Rpalm=ext["palm"], torso=(0.0, 4.0, 5.0),
          neck=(0.0, -3.0, 0.0))
    tl.hold(3.1 - tl.t)
    s = tl.sample(t)
    env = window(t, 1.4, 2.6, 0.15)
    s["Rw"][:, 1] += 3.5 * env * np.sin(2 * math.pi * 2.5 * (t - 1.4))
    s["Rhand"][:, 1] += 6.0 * env * np.sin(2 * math.pi * 2.5 * (t - 1.4) - 0.5)
    apply_timeline(p, s)
    p.windows = {"extend": (0.3, 1.1), "shake": (1.4, 2.6)}
    add_life(p, 103)
    return p


def demo_introduce() -> Plan:
    p = new_plan("introduce", 3.2, "Presenting / introducing a place: both arms open out to the "
                 "sides and forward with open palms turned up (0.3-1.2 s), hold while the chest "
                 "opens, then back to rest (2.2-3.0 s).")
    t = p.times
    open1 = dict(w=(30.0, -20.0, 30.0), pole=(0.6, -1.0, -0.4), palm=(0.3, 0.85, 0.35))
    open2 = dict(w=(34.0, -17.0, 27.0), pole=(0.6, -1.0, -0.4), palm=(0.35, 0.85, 0.3))
    tl = arm_timeline()
    tl.hold(0.3)
    tl.to(0.9, Lw=open1["w"], Lpole=open1["pole"], Lpalm=open1["palm"],
          Rw=open1["w"], Rpole=open1["pole"], Rpalm=open1["palm"], Lhand=(0.0, -15.0),
          Rhand=(0.0, -15.0), torso=(0.0, -2.5, 0.0), neck=(0.0, -3.0, 0.0))
    tl.to(1.0, Lw=open2["w"], Rw=open2["w"], Lpalm=open2["palm"], Rpalm=open2["palm"],
          torso=(0.0, -3.5, 0.0))
    tl.to(0.8, Lw=REST["w"], Lpole=REST["pole"], Lpalm=REST["palm"],
          Rw=REST["w"], Rpole=REST["pole"], Rpalm=REST["palm"], Lhand=(0.0, 0.0),
          Rhand=(0.0, 0.0), torso=(0.0, 0.0, 0.0), neck=(0.0, 0.0, 0.0))
    tl.hold(3.2 - tl.t)
    # the left arm leads a little: less symmetric, more human
    s = tl.sample(t, shift={"Rw": 0.07, "Rpole": 0.07, "Rpalm": 0.07})
    apply_timeline(p, s)
    p.windows = {"open": (0.3, 1.2), "present": (1.2, 2.2), "return": (2.2, 3.0)}
    add_life(p, 104)
    return p


# boxing poses, world-aligned outward coordinates relative to the (moving) shoulder
GUARD_L = dict(w=(-9.0, 6.0, 24.0), pole=(0.35, -1.0, -0.1), palm=(-1.0, 0.0, -0.25))
GUARD_R = dict(w=(-9.0, 2.0, 22.0), pole=(0.35, -1.0, -0.1), palm=(-1.0, 0.0, -0.25))
JAB = dict(w=(-7.0, 3.0, 51.0), pole=(0.5, -1.0, 0.0), palm=(0.0, -1.0, 0.0))
STRAIGHT = dict(w=(-10.0, 4.0, 51.0), pole=(0.5, -1.0, 0.0), palm=(0.0, -1.0, 0.0))
DROP = dict(w=(4.0, -48.0, 11.0), pole=(0.25, 0.0, -1.0), palm=(-1.0, 0.0, 0.2))
BOX_SEQUENCE = ("guard", "jab", "jab", "straight", "jab", "straight", "drop",
                "guard", "straight", "jab", "jab", "straight", "drop",
                "guard", "jab", "straight", "jab", "drop")


def demo_boxing() -> Plan:
    rng = np.random.default_rng(7)
    # build the timeline first to know the duration
    tl = arm_timeline(Lw=DROP["w"], Lpole=DROP["pole"], Lpalm=DROP["palm"],
                      Rw=DROP["w"], Rpole=DROP["pole"], Rpalm=DROP["palm"])
    events = []
    tl.hold(0.6)
    stance_yaw = -12.0  # orthodox stance: left side forward
    for act in BOX_SEQUENCE:
        t0 = tl.t
        if act == "guard":
            tl.to(0.55, Lw=GUARD_L["w"], Lpole=GUARD_L["pole"], Lpalm=GUARD_L["palm"],
                  Rw=GUARD_R["w"], Rpole=GUARD_R["pole"], Rpalm=GUARD_R["palm"],
                  torso=(0.0, 5.0, stance_yaw * 0.6), hipsrot=(0.0, 0.0, stance_yaw * 0.4),
                  hips=(0.0, -2.0, 0.0), neck=(0.0, 7.0, 0.0))
        elif act == "jab":
            tl.to(0.16, Lw=JAB["w"], Lpole=JAB["pole"], Lpalm=JAB["palm"],
                  torso=(0.0, 6.0, -16.0), hipsrot=(0.0, 0.0, -7.0), hips=(0.0, -2.0, 2.0))
            tl.hold(0.06)
            tl.to(0.24, Lw=GUARD_L["w"], Lpole=GUARD_L["pole"], Lpalm=GUARD_L["palm"],
                  torso=(0.0, 5.0, stance_yaw * 0.6), hipsrot=(0.0, 0.0, stance_yaw * 0.4),
                  hips=(0.0, -2.0, 0.0))
        elif act == "straight":
            tl.to(0.21, Rw=STRAIGHT["w"], Rpole=STRAIGHT["pole"], Rpalm=STRAIGHT["palm"],
                  torso=(0.0, 7.0, 20.0), hipsrot=(0.0, 0.0, 12.0), hips=(0.0, -3.0, 3.0))
            tl.hold(0.07)
            tl.to(0.3, Rw=GUARD_R["w"], Rpole=GUARD_R["pole"], Rpalm=GUARD_R["palm"],
                  torso=(0.0, 5.0, stance_yaw * 0.6), hipsrot=(0.0, 0.0, stance_yaw * 0.4),
                  hips=(0.0, -2.0, 0.0))
        elif act == "drop":
            tl.to(0.6, Lw=DROP["w"], Lpole=DROP["pole"], Lpalm=DROP["palm"],
                  Rw=DROP["w"], Rpole=DROP["pole"], Rpalm=DROP["palm"],
                  torso=(0.0, 0.0, 0.0), hipsrot=(0.0, 0.0, 0.0), hips=(0.0, 0.0, 0.0),
                  neck=(0.0, 0.0, 0.0))
        events.append((act, round(t0, 4), round(tl.t, 4)))
        pause = {"guard": 0.45, "jab": 0.35, "straight": 0.45, "drop": 0.7}[act]
        tl.hold(pause * float(rng.uniform(0.7, 1.35)))
    tl.hold(0.4)
    duration = math.floor(tl.t * FPS) / FPS
    p = new_plan("boxing", duration, "Boxing: guard (fists up by the chin), left jab, right "
                 "straight punch and dropping the guard, 18 actions in varied order.")
    t = p.times
    s = tl.sample(t)
    # light bouncing on the balls of the feet while in guard
    guard_on = np.clip(s["neck"][:, 1] / 7.0, 0.0, 1.0)
    s["hips"][:, 1] += guard_on * 0.9 * np.sin(2 * math.pi * 1.6 * t)
    apply_timeline(p, s)
    p.arm_frame = "world"
    p.gaze = 0.8
    p.ankles = {"L": np.array([13.0, ANKLE_Y, 9.0]), "R": np.array([-12.0, ANKLE_Y, -9.0])}
    p.foot_yaw = {"L": 5.0, "R": -25.0}
    p.hips_pos[:, 1] -= 1.5
    p.windows = {f"{i:02d}_{a}": (t0, t1) for i, (a, t0, t1) in enumerate(events)}
    add_life(p, 105, breath=0.6, sway=0.5, arm_noise=0.2)
    return p


DANCE_UP = dict(w=(17.0, 47.0, 10.0), pole=(0.8, -0.4, -0.3), palm=(-0.3, 0.0, 1.0))
DANCE_SHOULDER = dict(w=(13.0, 8.0, 22.0), pole=(0.8, -1.0, -0.3), palm=(0.0, 0.0, 1.0))
DANCE_FRONT = dict(w=(-15.0, -18.0, 32.0), pole=(0.6, -1.0, -0.2), palm=(-1.0, 0.0, 0.0))
DANCE_OUT = dict(w=(48.0, 6.0, 12.0), pole=(0.0, -1.0, -0.4), palm=(0.0, -1.0, 0.2))
SWING_IN = dict(w=(-20.0, -33.0, 29.0), pole=(0.3, -1.0, -0.6), palm=(-0.6, 0.3, 0.6))
SWING_OUT = dict(w=(26.0, -38.0, 6.0), pole=(0.0, -0.4, -1.0), palm=(-0.5, 0.0, 0.8))


def _both(tl, dur, left, right, **kw):
    tl.to(dur, Lw=left["w"], Lpole=left["pole"], Lpalm=left["palm"],
          Rw=right["w"], Rpole=right["pole"], Rpalm=right["palm"], **kw)


def _scaled(pose, k):
    """A pose with the wrist moved ``k`` times as far from the rest wrist."""
    out = dict(pose)
    out["w"] = tuple(np.asarray(REST["w"]) + k * (np.asarray(pose["w"]) - np.asarray(REST["w"])))
    return out


def demo_dance_a() -> Plan:
    beat = 0.5  # 120 bpm
    modes = {k: "cr" for k in ("Lw", "Rw", "Lpole", "Rpole", "Lpalm", "Rpalm", "torso", "hips")}
    tl = arm_timeline(modes=modes)
    tl.hold(0.5)
    bars = []

    def swing(right_side: bool, k=1.0, dur=beat):
        # both arms swing to one side together, the torso sways with them
        if right_side:   # toward the character's right (-X)
            _both(tl, dur, _scaled(SWING_IN, k), _scaled(SWING_OUT, k),
                  torso=(-4.0 * k, 2.0, -9.0 * k), hips=(-3.0 * k, 0.0, 0.0))
        else:
            _both(tl, dur, _scaled(SWING_OUT, k), _scaled(SWING_IN, k),
                  torso=(4.0 * k, 2.0, 9.0 * k), hips=(3.0 * k, 0.0, 0.0))

    def up(dur=beat):
        _both(tl, dur, DANCE_UP, DANCE_UP, torso=(0.0, -3.0, 0.0), hips=(0.0, 0.0, 0.0))

    def shoulders(dur=beat):
        _both(tl, dur, DANCE_SHOULDER, DANCE_SHOULDER, torso=(0.0, 2.0, 0.0))

    t0 = tl.t
    for i in range(4):                     # bar 1: swing R L R L
        swing(i % 2 == 0)
    bars.append(("swing", t0, tl.t)); t0 = tl.t
    up(); shoulders(); up(); shoulders()   # bar 2: arms up, down to the shoulders
    bars.append(("arms_up", t0, tl.t)); t0 = tl.t
    swing(True); swing(False)              # bar 3: swing twice, hands meet in front
    _both(tl, beat, DANCE_FRONT, DANCE_FRONT, torso=(0.0, 5.0, 0.0), hips=(0.0, 0.0, 0.0))
    tl.hold(beat)
    bars.append(("swing_clap", t0, tl.t)); t0 = tl.t
    _both(tl, beat, DANCE_OUT, DANCE_OUT, torso=(0.0, -2.0, 0.0))   # bar 4: out, up, out, in
    up()
    _both(tl, beat, DANCE_OUT, DANCE_OUT, torso=(0.0, -2.0, 0.0))
    _both(tl, beat, DANCE_FRONT, DANCE_FRONT, torso=(0.0, 4.0, 0.0))
    bars.append(("out_up", t0, tl.t)); t0 = tl.t
    swing(True, k=1.25); swing(False, k=1.25)   # bar 5: bigger swings, then arms up
    up(1.5 * beat)
    tl.hold(0.5 * beat)
    bars.append(("big_swing_up", t0, tl.t)); t0 = tl.t
    _both(tl, 2 * beat, REST, REST, torso=(0.0, 0.0, 0.0), hips=(0.0, 0.0, 0.0))
    bars.append(("finish", t0, tl.t))
    tl.hold(0.3)
    duration = math.floor(tl.t * FPS) / FPS
    p = new_plan("dance_a", duration, "Dance phrase A (120 bpm): both arms swing side to side "
                 "with torso sway, arms up / hands to shoulders, hands meet in front, arms out; "
                 "knees bounce on every beat.")
    t = p.times
    s = tl.sample(t)
    active = window(t, 0.5, bars[-1][1], 0.4)
    s["hips"][:, 1] += active * (-1.6 + 1.6 * np.cos(2 * math.pi * (t - 0.5) / beat))
    s["neck"][:, 1] += active * 3.0 * np.sin(2 * math.pi * (t - 0.5) / beat)
    apply_timeline(p, s)
    p.windows = {name: (a, b) for name, a, b in bars}
    add_life(p, 106, breath=0.5)
    return p


PUMP_UP = dict(w=(9.0, 48.0, 14.0), pole=(1.0, 0.0, -0.3), palm=(-0.2, 0.0, 1.0))
PUMP_HALF = dict(w=(13.0, 26.0, 22.0), pole=(1.0, -0.6, -0.3), palm=(-0.2, 0.0, 1.0))
HIP_HAND = dict(w=(9.0, -37.0, -3.0), pole=(1.0, 0.1, -0.4), palm=(-1.0, 0.0, 0.0))
MID = dict(w=(6.0, -18.0, 26.0), pole=(0.6, -1.0, -0.3), palm=(-0.6, -0.6, 0.3))
WIDE = dict(w=(44.0, 18.0, 16.0), pole=(0.0, -1.0, -0.5), palm=(0.0, 0.0, 1.0))
CROSS_L = dict(w=(-24.0, -20.0, 30.0), pole=(0.5, -1.0, -0.3), palm=(-0.3, 0.0, -1.0))
CROSS_R = dict(w=(-24.0, -23.0, 36.0), pole=(0.5, -1.0, -0.3), palm=(-0.3, 0.0, -1.0))
ROLL_C = dict(w=(-13.0, -17.0, 30.0), pole=(0.6, -1.0, -0.2), palm=(-0.4, -0.8, 0.0))


def demo_dance_b() -> Plan:
    beat = 0.56  # 107 bpm
    modes = {k: "cr" for k in ("Lw", "Rw", "Lpole", "Rpole", "Lpalm", "Rpalm", "torso", "hips")}
    tl = arm_timeline(modes=modes)
    tl.hold(0.5)
    bars, rolls = [], []

    def pump(left: bool, dur=beat, quick=False):
        up_pose, down_pose = (PUMP_HALF, MID) if quick else (PUMP_UP, HIP_HAND)
        a, b = (up_pose, down_pose) if left else (down_pose, up_pose)
        sway = 1.0 if left else -1.0
        _both(tl, dur, a, b, torso=(-5.0 * sway, 0.0, 4.0 * sway), hips=(4.0 * sway, 0.0, 0.0))

    t0 = tl.t
    pump(True); _both(tl, beat, MID, MID, torso=(0.0, 2.0, 0.0), hips=(0.0, 0.0, 0.0))
    pump(False); _both(tl, beat, MID, MID, torso=(0.0, 2.0, 0.0), hips=(0.0, 0.0, 0.0))
    bars.append(("pump", t0, tl.t)); t0 = tl.t
    _both(tl, 0.5 * beat, ROLL_C, ROLL_C, torso=(0.0, 4.0, 0.0))   # bar 2: forearm roll
    rolls.append((tl.t, tl.t + 3.0 * beat, 1.0))
    tl.hold(3.0 * beat)
    _both(tl, 0.5 * beat, MID, MID)
    bars.append(("roll", t0, tl.t)); t0 = tl.t
    for i in range(2):                                                  # bar 3: open, cross
        _both(tl, beat, WIDE, WIDE, torso=(0.0, -4.0, 0.0))
        _both(tl, beat, CROSS_L, CROSS_R, torso=(0.0, 5.0, 0.0))
    bars.append(("open_cross", t0, tl.t)); t0 = tl.t
    for i in range(4):                                                  # bar 4: quick pumps,
        pump(i % 2 == 1, 0.75 * beat, quick=True)                       # roll back and open
    _both(tl, 0.5 * beat, ROLL_C, ROLL_C, torso=(0.0, 4.0, 0.0), hips=(0.0, 0.0, 0.0))
    rolls.append((tl.t, tl.t + 1.5 * beat, -1.0))
    tl.hold(1.5 * beat)
    _both(tl, beat, WIDE, WIDE, torso=(0.0, -5.0, 0.0))
    bars.append(("pump_roll_open", t0, tl.t)); t0 = tl.t
    tl.hold(0.5 * beat)
    _both(tl, 1.5 * beat, REST, REST, torso=(0.0, 0.0, 0.0), hips=(0.0, 0.0, 0.0))
    bars.append(("finish", t0, tl.t))
    tl.hold(0.3)
    duration = math.floor(tl.t * FPS) / FPS
    p = new_plan("dance_b", duration, "Dance phrase B (107 bpm): alternating one-arm pumps "
                 "overhead with hip sway, forearms rolling in front of the chest, arms open "
                 "wide and cross, quick pumps, roll back, open.")
    t = p.times
    s = tl.sample(t)
    for r0, r1, direction in rolls:
        w = window(t, r0, r1, 0.25)
        ang = direction * 2 * math.pi * (t - r0) / (1.5 * beat)   # one turn per 1.5 beats
        for side, ph in (("L", 0.0), ("R", math.pi)):
            circ = np.stack([np.zeros_like(t), 7.0 * np.sin(ang + ph),
                             7.0 * (np.cos(ang + ph) - 1.0) * 0.8], axis=1)
            s[side + "w"] += w[:, None] * circ
    active = window(t, 0.5, bars[-1][1], 0.4)
    s["hips"][:, 1] += active * (-1.3 + 1.3 * np.cos(2 * math.pi * (t - 0.5) / beat))
    s["hipsrot"][:, 2] += active * 5.0 * np.sin(2 * math.pi * (t - 0.5) / (2 * beat))
    apply_timeline(p, s)
    p.windows = {name: (a, b) for name, a, b in bars}
    add_life(p, 107, breath=0.5)
    return p


#: Shape drawings: the plane in front of the left shoulder (outward coords).
SHAPE_CENTRE = np.array([-9.0, -6.0, 36.0])
SHAPE_POLE = (0.5, -1.0, -0.3)
SHAPE_PALM = (0.0, -0.4, 1.0)


def heart_curve(u: np.ndarray, width: float = 35.0) -> np.ndarray:
    """Heart in the x-y plane, (len(u), 2) cm; u in [0, 1] starts and ends at the top
    notch, passes the bottom point at u = 0.5.  Centred on its bounding box."""
    a = 2 * math.pi * u
    x = 16 * np.sin(a) ** 3
    y = 13 * np.cos(a) - 5 * np.cos(2 * a) - 2 * np.cos(3 * a) - np.cos(4 * a)
    k = width / 32.0
    y_mid = (11.9233 - 17.0) / 2.0  # the curve spans y in [-17, 11.92]
    return np.stack([k * x, k * (y - y_mid)], axis=1)


def infinity_curve(u: np.ndarray, width: float = 36.0, height: float = 19.0) -> np.ndarray:
    """Lemniscate of Bernoulli (figure eight on its side), (len(u), 2) cm; u in [0, 1]
    is one full figure starting and ending at the crossing point in the centre."""
    a = math.pi / 2 + 2 * math.pi * u
    d = 1 + np.sin(a) ** 2
    x = np.cos(a) / d
    y = np.sin(a) * np.cos(a) / d
    return np.stack([x * width / 2.0, y * height / (2 * 0.35355339)], axis=1)


def _shape_demo(name, duration, description, curve, t_draw0, t_draw1, seed) -> Plan:
    p = new_plan(name, duration, description)
    t = p.times
    start = SHAPE_CENTRE + np.append(curve(np.array([0.0]))[0], 0.0)
    tl = arm_timeline(modes={"Lw": "cr"})
    tl.hold(0.2)
    tl.to(t_draw0 - 0.2, Lw=start, Lpole=SHAPE_POLE, Lpalm=SHAPE_PALM, neck=(0.0, 4.0, 3.0),
          torso=(0.0, 1.5, 0.0))
    tl.hold(duration - tl.t)
    s = tl.sample(t)
    draw = (t >= t_draw0) & (t <= t_draw1)
    u = smooth_progress(int(draw.sum()))
    pts = curve(u)
    s["Lw"][draw] = SHAPE_CENTRE + np.column_stack([pts, np.zeros(len(pts))])
    s["Lw"][t > t_draw1] = s["Lw"][draw][-1]
    apply_timeline(p, s)
    p.windows = {"approach": (0.2, t_draw0), "draw": (t_draw0, t_draw1)}
    add_life(p, seed, breath=0.5, sway=0.4, arm_noise=0.0)
    return p


def demo_heart() -> Plan:
    return _shape_demo(
        "heart", 4.2, "The left hand draws a heart (35 cm wide) in the air 36 cm in front "
        "of the shoulder: from the top notch over the outer lobe down to the point and up "
        "over the inner lobe (1.0-3.7 s).", heart_curve, 1.0, 3.7, 108)


def demo_infinity() -> Plan:
    return _shape_demo(
        "infinity", 4.8, "The left hand draws an infinity symbol (figure eight on its side, "
        "36 cm wide) twice in the air 36 cm in front of the shoulder (0.9-4.5 s).",
        lambda u: infinity_curve(2.0 * u), 0.9, 4.5, 109)


DEMOS = {
    "raise_left": demo_raise_left,
    "wave": demo_wave,
    "handshake": demo_handshake,
    "introduce": demo_introduce,
    "boxing": demo_boxing,
    "dance_a": demo_dance_a,
    "dance_b": demo_dance_b,
    "heart": demo_heart,
    "infinity": demo_infinity,
}


@dataclass
class Clip:
    plan: Plan
    channels: np.ndarray
    targets: dict
    text: str


def author(name: str) -> Clip:
    """Build one demo: its plan, BVH channels, intended wrist targets (cm) and BVH text."""
    plan = DEMOS[name]()
    out = solve(plan)
    text = bvh_text(out["channels"])
    rounded = np.round(out["channels"], 4)
    return Clip(plan=plan, channels=rounded, targets=out["targets"], text=text)


def write_all(out_dir: Path, names=None) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clips = {}
    for name in names or DEMOS:
        clip = author(name)
        (out_dir / f"{name}.bvh").write_bytes(clip.text.encode("ascii"))
        clips[name] = clip
    return clips


# --------------------------------------------------------------------------------------
# Pictures
# --------------------------------------------------------------------------------------

def plot_clip(clip: Clip, path: Path, dpi: int = 70):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos, ends = forward_kinematics(clip.channels)
    t = clip.plan.times
    lw, rw = pos[:, INDEX["LeftHand"]], pos[:, INDEX["RightHand"]]
    fig = plt.figure(figsize=(13.0, 3.5), dpi=dpi)
    ax3 = fig.add_subplot(1, 4, 1, projection="3d")
    axf = fig.add_subplot(1, 4, 2)
    axs = fig.add_subplot(1, 4, 3)
    axt = fig.add_subplot(1, 4, 4)
    # a posed skeleton at the frame of the highest or most forward left/right wrist excursion
    rest = pos[0]
    exc = np.linalg.norm(lw - lw[0], axis=1) + np.linalg.norm(rw - rw[0], axis=1)
    key = int(np.argmax(exc))

    def bones(f):
        segs = []
        for j in range(len(SKELETON)):
            if PARENT[j] >= 0:
                segs.append((pos[f, PARENT[j]], pos[f, j]))
            if j in END_SITE:
                segs.append((pos[f, j], ends[j][f]))
        return segs

    # 3-D axes (forward z, left x, up y): a right-handed frame, so the body is not mirrored
    for f, col in ((0, "0.75"), (key, "0.35")):
        for a, b in bones(f):
            ax3.plot([a[2], b[2]], [a[0], b[0]], [a[1], b[1]], color=col, lw=1.2)
            axf.plot([a[0], b[0]], [a[1], b[1]], color=col, lw=1.2)
            axs.plot([a[2], b[2]], [a[1], b[1]], color=col, lw=1.2)
    ax3.plot(lw[:, 2], lw[:, 0], lw[:, 1], color="tab:blue", lw=1.5, label="left wrist")
    ax3.plot(rw[:, 2], rw[:, 0], rw[:, 1], color="tab:red", lw=1.5, label="right wrist")
    ax3.set_xlabel("z (fwd)", fontsize=7)
    ax3.set_ylabel("x (left)", fontsize=7)
    ax3.set_zlabel("y (up)", fontsize=7)
    ax3.set_xlim(-40, 80)
    ax3.set_ylim(-60, 60)
    ax3.set_zlim(40, 180)
    ax3.view_init(elev=14, azim=35)
    ax3.legend(loc="upper left", fontsize=7)
    ax3.set_title(f"{clip.plan.name}: 3-D", fontsize=9)
    axf.plot(lw[:, 0], lw[:, 1], color="tab:blue", lw=1.5)
    axf.plot(rw[:, 0], rw[:, 1], color="tab:red", lw=1.5)
    axf.set_aspect("equal")
    axf.set_xlim(-70, 70)
    axf.set_ylim(60, 190)
    axf.set_title("front view (its left = +x, on the right)", fontsize=9)
    axf.set_xlabel("x cm")
    axs.plot(lw[:, 2], lw[:, 1], color="tab:blue", lw=1.5)
    axs.plot(rw[:, 2], rw[:, 1], color="tab:red", lw=1.5)
    axs.set_aspect("equal")
    axs.set_xlim(-40, 80)
    axs.set_ylim(60, 190)
    axs.set_title("side view from its right (facing +z)", fontsize=9)
    axs.set_xlabel("z cm")
    axt.plot(t, lw[:, 1], color="tab:blue", lw=1.2, label="L height y")
    axt.plot(t, rw[:, 1], color="tab:red", lw=1.2, label="R height y")
    axt.plot(t, lw[:, 2] + 100, color="tab:blue", lw=1.0, ls="--", label="L fwd z + 100")
    axt.plot(t, rw[:, 2] + 100, color="tab:red", lw=1.0, ls="--", label="R fwd z + 100")
    axt.set_xlabel("time s")
    axt.set_ylim(60, 190)
    axt.legend(fontsize=6, loc="lower right", ncol=2)
    axt.set_title("wrist height / forward (cm)", fontsize=9)
    for ax in (axf, axs, axt):
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    ax3.tick_params(labelsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    import io
    from PIL import Image
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    buf.seek(0)
    img = Image.open(buf).convert("RGB").quantize(colors=48, method=Image.Quantize.MEDIANCUT)
    img.save(path, format="PNG", optimize=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEMO_DIR, help="folder for the BVH files")
    ap.add_argument("--img", type=Path, default=IMG_DIR, help="folder for the pictures")
    ap.add_argument("--no-plots", action="store_true", help="write the BVH files only")
    ap.add_argument("names", nargs="*", help="demos to write (default: all)")
    args = ap.parse_args(argv)
    clips = write_all(args.out, args.names or None)
    for name, clip in clips.items():
        size = len(clip.text)
        print(f"{name:11s} {clip.plan.n:4d} frames  {clip.plan.times[-1]:5.2f} s  {size / 1024:6.1f} KB")
        if not args.no_plots:
            plot_clip(clip, args.img / f"{name}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
