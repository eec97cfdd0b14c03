"""Benchmark: what validation costs (issue 4, item 4).

    python bench/bench_validate.py

Prints, per robot:
- pair counts: all pairs of bodies on different joints, then what is left
  after the SRDF, after removing adjacent bodies, after removing bodies that
  touch at standing (the candidates), and the pairs that move in the
  benchmark motion;
- per-posture self-collision cost (median over 40 postures of the motion):
  all pairs on meshes (Pinocchio ``computeCollisions``), candidates on
  meshes, moving pairs on meshes, moving pairs as convex-hull distances,
  moving pairs as mesh distances (what the travel bound needs without
  hulls), and the amortized cost per coarse check of the full scheme (bounding
  spheres + hulls + refinement);
- full ``validate`` of a 60 s motion at 100 Hz (arms, torso and head moving
  as content does), with and without the bounding-sphere screen, per stage.
Target: a few seconds at most on g1 and talos.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from mscript.robots import load_robot  # noqa: E402
from mscript.validate import (  # noqa: E402
    check_collisions,
    collision_model,
    full_configurations,
    sinusoid_trajectory,
    validate,
)

#: A content-like motion per robot: both arms, the torso and the head (rad), period (s).
MOTIONS = {
    "g1": ({"left_shoulder_pitch_joint": -1.2, "left_shoulder_roll_joint": 0.6, "left_elbow_joint": -0.8,
            "right_shoulder_pitch_joint": -0.8, "right_shoulder_roll_joint": -0.4,
            "right_shoulder_yaw_joint": 0.5, "waist_yaw_joint": 0.3}, 3.0),
    "talos": ({"arm_left_1_joint": -0.8, "arm_left_2_joint": 0.5, "arm_left_4_joint": -0.8,
               "arm_right_1_joint": 0.5, "arm_right_2_joint": -0.4, "arm_right_4_joint": -1.0,
               "torso_1_joint": 0.3, "head_1_joint": 0.4}, 4.0),
    "romeo": ({"LShoulderPitch": -1.0, "LElbowRoll": -0.8, "RShoulderPitch": -0.6, "RShoulderYaw": -0.4,
               "TrunkYaw": 0.2, "NeckYaw": 0.4}, 4.0),
    "icub": ({"l_shoulder_pitch": -1.0, "l_elbow": 0.8, "r_shoulder_pitch": -0.6, "r_shoulder_roll": 0.3,
              "neck_yaw": 0.4}, 4.0),
}


def median_ms(fn, postures) -> float:
    out = []
    for q in postures:
        t = time.perf_counter()
        fn(q)
        out.append(time.perf_counter() - t)
    return statistics.median(out) * 1e3


def pair_counts(robot, cm):
    model = robot.model
    gm = pin.buildGeomFromUrdf(model, str(robot.urdf_path), pin.GeometryType.COLLISION,
                               package_dirs=[str(robot.package_dir)])
    gm.addAllCollisionPairs()
    n_all = len(gm.collisionPairs)
    n_srdf = n_all - len(cm.removed["srdf"])
    n_adj = n_srdf - len(cm.removed["adjacent"])
    return gm, n_all, n_srdf, n_adj, cm.n_pairs


def per_posture(robot, cm, gm_all, postures, moving):
    model = robot.model
    data = model.createData()
    gd_all = pin.GeometryData(gm_all)
    md = pin.GeometryData(cm.mesh)
    hd = pin.GeometryData(cm.hull)
    mov_md = pin.GeometryData(cm.mesh)
    mov_md.deactivateAllCollisionPairs()
    hd.deactivateAllCollisionPairs()
    for k in np.where(moving)[0]:
        mov_md.activateCollisionPair(int(k))
        hd.activateCollisionPair(int(k))
    return {
        "all pairs, meshes": median_ms(lambda q: pin.computeCollisions(model, data, gm_all, gd_all, q, False), postures),
        "candidates, meshes": median_ms(lambda q: pin.computeCollisions(model, data, cm.mesh, md, q, False), postures),
        "moving, meshes": median_ms(lambda q: pin.computeCollisions(model, data, cm.mesh, mov_md, q, False), postures),
        "moving, hull dist": median_ms(lambda q: pin.computeDistances(model, data, cm.hull, hd, q), postures),
        "moving, mesh dist": median_ms(lambda q: pin.computeDistances(model, data, cm.mesh, mov_md, q), postures[:4]),
    }


def main() -> None:
    print(f"pinocchio {pin.__version__}; 60 s motions at 100 Hz, coarse checks at 25 Hz\n")
    rows = []
    for name, (amps, period) in MOTIONS.items():
        robot = load_robot(name)
        t = time.perf_counter()
        cm = collision_model(robot)
        build = time.perf_counter() - t
        tr = sinusoid_trajectory(robot, amps, period=period, duration=60.0, rate=100.0)
        q, _ = full_configurations(tr, robot)
        moving = cm.pair_joints[:, np.ptp(q, axis=0) > 1e-12].any(axis=1)
        gm_all, n_all, n_srdf, n_adj, n_cand = pair_counts(robot, cm)
        postures = q[np.linspace(0, int(period * 100), 40).astype(int)]
        costs = per_posture(robot, cm, gm_all, postures, moving)

        validate(sinusoid_trajectory(robot, amps, period=period, duration=2.0), robot)  # warm-up
        t = time.perf_counter()
        report = validate(tr, robot)
        total = time.perf_counter() - t
        c = report.collision
        t = time.perf_counter()
        no_spheres = check_collisions(cm, robot.model, q, 100.0, spheres=False)
        t_no_spheres = time.perf_counter() - t
        assert no_spheres.hits == c.hits
        scheme_ms = c.seconds / c.n_checks * 1e3

        print(f"== {name}: {cm.mesh.ngeoms} collision bodies; geometry built in {build:.2f} s "
              f"(SRDF: {cm.srdf_path.name if cm.srdf_path else 'none'})")
        print(f"   pairs: all {n_all} -> SRDF {n_srdf} -> non-adjacent {n_adj} -> not touching at standing "
              f"{n_cand} -> moving in the motion {int(moving.sum())}")
        if cm.standing_contacts:
            print(f"   touching at standing (removed): {len(cm.standing_contacts)}: "
                  + ", ".join(f"{a}/{b}" for a, b in cm.standing_contacts))
        print("   per posture: " + "; ".join(f"{k} {v:.3f} ms" for k, v in costs.items())
              + f"; spheres+hulls (amortized per check) {scheme_ms:.3f} ms")
        print(f"   validate 60 s: {total:.2f} s total ({', '.join(f'{k} {v:.2f} s' for k, v in report.seconds.items() if k != 'total')}); "
              f"collision without the sphere screen {t_no_spheres:.2f} s")
        print(f"   {c.n_checks} checks, {c.n_hull_queries} hull and {c.n_mesh_queries} mesh queries, "
              f"{c.n_refined_samples} refined samples, max travel bound {c.max_travel * 1000:.0f} mm; "
              f"min distance {c.min_distance * 1000:.1f} mm ({' / '.join(c.min_bodies) if c.min_bodies else '-'}); "
              f"balance margin {report.balance_margin * 100:.1f} cm; "
              f"{'ok' if report.ok else f'{len(report.violations)} violations'}\n")
        rows.append((name, total))
    for name, total in rows:
        if name in ("g1", "talos"):
            print(f"target: {name} 60 s validation {total:.2f} s (a few seconds at most): {'ok' if total < 3.0 else 'MISSED'}")


if __name__ == "__main__":
    main()
