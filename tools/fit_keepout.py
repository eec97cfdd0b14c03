"""Fit a robot profile's ``[keepout]`` table to its collision meshes, and print it.

    python tools/fit_keepout.py g1 [--margin 0.02] [--points 5] [--pad 0.005]

What it does (all in metres, every number printed is reproducible from the
URDF's collision meshes as example-robot-data ships them):

* **Volumes** (torso, pelvis, hips, thighs, head: the links listed per robot in
  :data:`BODY` below, none of them moved by an arm). For each link, the vertices
  of its collision shapes, in the link frame, and points on a 1 cm grid inside
  their convex hull (the hull, not the mesh: conservative), are split into ``k``
  clusters (k-means, deterministic start: farthest-point seeding), and each
  cluster gets the smallest capsule (among a few radii) that contains all its
  points: axis = the cluster's principal axis, radius = the largest distance
  from it (times 1, 1.1, 1.25 or 1.5, whichever gives the smallest capsule),
  end points as far in as that radius allows, plus ``--pad``. ``k`` per link is
  chosen in :data:`BODY` (wide, flat links need several capsules so that no one
  of them bulges far beyond the mesh). A capsule whose segment shrinks to a
  point is printed as a sphere.
* **Control points**, per arm: the vertices of every collision shape that the
  last arm joint carries (forearm, wrist, hand, fingers; the wrist joints are
  not driven, so they stay at standing), in the profile's elbow frame, are cut
  into ``--points`` equal slabs along their principal axis; each slab gets a
  sphere centred on its points' centroid (on the slab's mid plane) that contains
  every point of the slab. So the spheres cover the forearm and the hand.
* It then prints, at the standing posture, the clearance of every control point
  from every volume (``distance - radii``; the IK keeps it above ``--margin``).

The output is a TOML fragment to paste into ``library/robots/<robot>.toml``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pinocchio as pin  # noqa: E402
from scipy.spatial import ConvexHull, Delaunay  # noqa: E402

from mscript.robots import SIDES, load_robot  # noqa: E402
from mscript.validate.geometry import collision_model, geometry_points  # noqa: E402

#: Robot -> (volume name, link, capsules). The links an arm can reach: torso, pelvis, hips, thighs, head.
BODY: dict[str, list[tuple[str, str, int]]] = {
    "g1": [("torso", "torso_link", 3), ("head", "head_link", 1), ("pelvis", "pelvis_contour_link", 1),
           ("l_hip_pitch", "left_hip_pitch_link", 1), ("r_hip_pitch", "right_hip_pitch_link", 1),
           ("l_hip_roll", "left_hip_roll_link", 1), ("r_hip_roll", "right_hip_roll_link", 1),
           ("l_thigh", "left_hip_yaw_link", 1), ("r_thigh", "right_hip_yaw_link", 1),
           ("l_knee", "left_knee_link", 1), ("r_knee", "right_knee_link", 1)],
    # talos: finer than the others (35 capsules): its hanging gripper is ~1-2 cm from the thigh
    # and the torso at standing, so coarse capsules (18) bulge into it by up to 7 cm.
    "talos": [("torso", "torso_2_link", 10), ("waist", "torso_1_link", 2), ("pelvis", "base_link", 6),
              ("head", "head_2_link", 2), ("neck", "head_1_link", 1),
              ("l_hip_1", "leg_left_1_link", 2), ("r_hip_1", "leg_right_1_link", 2),
              ("l_hip_2", "leg_left_2_link", 1), ("r_hip_2", "leg_right_2_link", 1),
              ("l_thigh", "leg_left_3_link", 4), ("r_thigh", "leg_right_3_link", 4)],
    "romeo": [("torso", "torso", 4), ("pelvis", "body", 3), ("head", "HeadRollLink", 1),
              ("neck", "NeckPitchLink", 1), ("l_thigh", "LHipPitchLink", 2), ("r_thigh", "RHipPitchLink", 2)],
    "icub": [("chest", "chest", 3), ("waist", "torso_1", 2), ("pelvis", "root_link", 1), ("head", "head", 1),
             ("l_hip_1", "l_hip_1", 1), ("r_hip_1", "r_hip_1", 1), ("l_hip_2", "l_hip_2", 1),
             ("r_hip_2", "r_hip_2", 1), ("l_thigh", "l_upper_leg", 2), ("r_thigh", "r_upper_leg", 2)],
}

POINT_NAMES = {3: ("elbow", "wrist", "hand"), 4: ("elbow", "forearm", "wrist", "hand"),
               5: ("elbow", "forearm", "wrist", "palm", "hand"), 6: ("elbow", "forearm", "forearm2", "wrist", "palm", "hand"),
               7: ("elbow", "forearm", "forearm2", "wrist", "palm", "hand", "fingers"),
               8: ("elbow", "forearm", "forearm2", "forearm3", "wrist", "palm", "hand", "fingers")}


def link_points(robot, cm, link: str) -> np.ndarray:
    """``(n, 3)`` vertices of every collision shape attached to ``link``, in its frame."""
    model = robot.model
    fid = model.getFrameId(link)
    out = []
    for g in cm.mesh.geometryObjects:
        if g.parentFrame != fid:
            continue
        # g.placement is relative to the parent joint; the frame's placement too
        M = model.frames[fid].placement.inverse() * g.placement
        out.append(geometry_points(g.geometry) @ np.asarray(M.rotation).T + M.translation)
    if not out:
        raise SystemExit(f"{robot.name}: link {link} has no collision shape")
    return np.vstack(out)


def hull_samples(pts: np.ndarray, step: float = 0.01) -> np.ndarray:
    """The points, their hull's vertices, and a grid inside the hull."""
    hull = ConvexHull(pts)
    v = pts[hull.vertices]
    lo, hi = v.min(0), v.max(0)
    axes = [np.arange(lo[i] + step / 2, hi[i], step) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = grid[Delaunay(v).find_simplex(grid) >= 0] if len(grid) else grid
    return np.vstack([v, inside])


def kmeans(x: np.ndarray, k: int, iters: int = 30) -> np.ndarray:
    """Cluster labels, deterministic (farthest-point seeds from the point farthest from the centroid)."""
    if k == 1:
        return np.zeros(len(x), dtype=int)
    seeds = [int(np.argmax(np.linalg.norm(x - x.mean(0), axis=1)))]
    d = np.linalg.norm(x - x[seeds[0]], axis=1)
    for _ in range(k - 1):
        seeds.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(x - x[seeds[-1]], axis=1))
    c = x[seeds].copy()
    for _ in range(iters):
        lab = np.argmin(np.linalg.norm(x[:, None] - c[None], axis=2), axis=1)
        c = np.array([x[lab == j].mean(0) if np.any(lab == j) else c[j] for j in range(k)])
    return lab


def fit_capsule(x: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The smallest (of a few radii) capsule ``(a, b, r)`` containing ``x``, grown by ``pad``."""
    c = x.mean(0)
    u = np.linalg.svd(x - c, full_matrices=False)[2][0]
    s = (x - c) @ u
    rho = np.linalg.norm((x - c) - s[:, None] * u, axis=1)
    best = None
    for f in (1.0, 1.1, 1.25, 1.5, 2.0):
        r = max(rho.max() * f, 1e-3)
        h = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
        s1, s0 = np.max(s - h), np.min(s + h)
        if s0 > s1:                                  # a sphere does: centre it, grow r to cover
            mid = c + 0.5 * (s0 + s1) * u
            r = float(np.max(np.linalg.norm(x - mid, axis=1)))
            a = b = mid
        else:
            a, b = c + s0 * u, c + s1 * u
        vol = np.pi * r * r * np.linalg.norm(b - a) + 4 / 3 * np.pi * r ** 3
        if best is None or vol < best[0]:
            best = (vol, a, b, r)
    _, a, b, r = best
    return a, b, r + pad


def fit_points(robot, cm, side: str, n: int) -> list[tuple[str, str, np.ndarray, float]]:
    """Control point spheres covering what the last arm joint carries, in the elbow frame."""
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.standing_q)
    elbow_frame = robot.frame_names[f"{side}_elbow"]
    fe = model.getFrameId(elbow_frame)
    last = max(model.getJointId(robot.joint_names[i]) for i in robot.limbs[f"{side}_arm"])
    subtree = set(model.subtrees[last])
    oMe_inv = data.oMf[fe].inverse()
    pts = []
    for g in cm.mesh.geometryObjects:
        if g.parentJoint in subtree:
            M = oMe_inv * data.oMi[g.parentJoint] * g.placement
            pts.append(geometry_points(g.geometry) @ np.asarray(M.rotation).T + M.translation)
    x = np.vstack(pts)
    c = x.mean(0)
    u = np.linalg.svd(x - c, full_matrices=False)[2][0]
    if c @ u < 0:                                    # point away from the elbow frame's origin
        u = -u
    s = (x - c) @ u
    edges = np.linspace(s.min(), s.max(), n + 1)
    out = []
    for i, name in enumerate(POINT_NAMES[n]):
        m = (s >= edges[i]) & (s <= edges[i + 1])
        xs = x[m]
        mid = 0.5 * (edges[i] + edges[i + 1])
        centre = xs.mean(0) + (mid - (xs.mean(0) - c) @ u) * u
        r = float(np.max(np.linalg.norm(xs - centre, axis=1)))
        out.append((name, elbow_frame, centre, r))
    return out


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(c):.4f}" for c in v) + "]"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", choices=sorted(BODY))
    ap.add_argument("--margin", type=float, default=0.02, help="clearance the IK keeps, m (printed into the table)")
    ap.add_argument("--points", type=int, default=5, choices=sorted(POINT_NAMES), help="control points per arm")
    ap.add_argument("--pad", type=float, default=0.005, help="added to every volume's radius, m")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    cm = collision_model(robot)
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.standing_q)

    print(f"[keepout]\n# Fitted by tools/fit_keepout.py {args.robot} --points {args.points} --pad {args.pad} "
          f"(see docs/robots.md).\nmargin = {args.margin}\n\n[keepout.volumes]")
    vols = []
    for name, link, k in BODY[args.robot]:
        pts = link_points(robot, cm, link)
        xs = hull_samples(pts)
        hull_vol = ConvexHull(pts).volume
        lab = kmeans(xs, k)
        caps = [fit_capsule(xs[lab == j], args.pad) for j in range(k) if np.any(lab == j)]
        cap_vol = sum(np.pi * r * r * np.linalg.norm(b - a) + 4 / 3 * np.pi * r ** 3 for a, b, r in caps)
        print(f"# {link}: hull {hull_vol * 1e3:.2f} L, {len(caps)} capsule(s) {cap_vol * 1e3:.2f} L")
        for j, (a, b, r) in enumerate(caps):
            vname = name if len(caps) == 1 else f"{name}_{j}"
            if np.allclose(a, b):
                print(f'{vname} = {{ link = "{link}", center = {_fmt(a)}, radius = {r:.4f} }}')
            else:
                print(f'{vname} = {{ link = "{link}", a = {_fmt(a)}, b = {_fmt(b)}, radius = {r:.4f} }}')
            M = data.oMf[model.getFrameId(link)]
            vols.append((vname, M.act(a), M.act(b), r))
    report = []
    for side in SIDES:
        print(f"\n[keepout.{side}]")
        for name, link, centre, r in fit_points(robot, cm, side, args.points):
            print(f'{name} = {{ link = "{link}", at = {_fmt(centre)}, radius = {r:.4f} }}')
            p = data.oMf[model.getFrameId(link)].act(centre)
            for vname, a, b, rv in vols:
                ab = b - a
                t = np.clip((p - a) @ ab / max(ab @ ab, 1e-18), 0, 1)
                report.append((float(np.linalg.norm(p - a - t * ab) - r - rv), side, name, vname))
    report.sort()
    print("\n# standing clearance (distance - radii, m), closest five:")
    for d, side, name, vname in report[:5]:
        print(f"#   {side} {name} - {vname}: {d:+.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
