"""The caches that make a cold run fast give the same results as no cache.

Correctness only (timings belong in ``bench/``): the collision geometry's disk
cache (``mscript.validate.geometry``), the key frames' spline without scipy,
the retargeting cache's light imports, and the viewer's static scene cache.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mscript.robots import load_robot
from mscript.validate import geometry as G
from mscript.validate import sinusoid_trajectory, validate

REPO = Path(__file__).resolve().parents[1]

MOTIONS = {
    "g1": {"left_shoulder_roll_joint": -0.95, "left_elbow_joint": -0.6, "waist_yaw_joint": 0.3},
    "talos": {"arm_left_2_joint": -0.6, "arm_left_4_joint": -1.6, "arm_left_1_joint": -0.6},
}


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in MOTIONS}


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """An empty disk cache and an empty in-process cache (restored after)."""
    monkeypatch.setenv("MSCRIPT_CACHE", str(tmp_path / "cache"))
    saved = dict(G._CACHE)
    G._CACHE.clear()
    yield tmp_path / "cache"
    G._CACHE.clear()
    G._CACHE.update(saved)


def _plain(value):
    """A report (dataclasses, arrays, mappings) as plain comparable values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name not in ("seconds",)}
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, dict) or hasattr(value, "items"):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return tuple(_plain(v) for v in value)
    if isinstance(value, float) and np.isnan(value):
        return "nan"
    return value


def _report(robot, tr, margin):
    rep = validate(tr, robot, margin=margin)
    d = _plain(rep)
    d.pop("seconds", None)
    return d


@pytest.mark.parametrize("name", sorted(MOTIONS))
@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_disk_cached_geometry_gives_the_same_report(robots, fresh, name, margin):
    robot = robots[name]
    tr = sinusoid_trajectory(robot, MOTIONS[name], period=2.0, duration=2.0, rate=100.0)

    built = G.collision_model(robot, disk_cache=False)
    assert not (fresh / "geometry").exists()
    without = _report(robot, tr, margin)

    G._CACHE.clear()
    G.collision_model(robot)                     # builds and writes the disk cache
    files = sorted(p.name for p in (fresh / "geometry").iterdir())
    assert [f.rsplit(".", 2)[-2:] if f.endswith(".bin") else f.rsplit(".", 1)[-1:] for f in files] == \
        [["hull", "bin"], ["mesh", "bin"], ["npz"]]

    G._CACHE.clear()
    loaded = G.collision_model(robot)            # read back
    assert loaded is not built
    assert not loaded.mesh_loaded                # the meshes wait until someone needs them
    assert loaded.hull == built.hull
    assert np.array_equal(loaded.pairs, built.pairs)
    assert dict(loaded.removed) == dict(built.removed)
    for f in ("pair_joints", "lever", "hull_overlaps_at_standing", "sphere_centres", "sphere_radii"):
        assert np.array_equal(getattr(loaded, f), getattr(built, f)), f
    assert (loaded.n_all_pairs, loaded.srdf_path, loaded.body_names) == \
        (built.n_all_pairs, built.srdf_path, built.body_names)
    with_cache = _report(robot, tr, margin)
    assert loaded.mesh_loaded
    assert loaded.mesh == built.mesh
    assert with_cache == without
    assert with_cache["violations"], "the motion should collide"


def _damage(path: Path, how: str) -> None:
    data = bytearray(path.read_bytes())
    if how == "truncate":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif how == "flip":
        i = len(data) // 2
        data[i] ^= 0xFF
        path.write_bytes(bytes(data))
    else:
        path.write_bytes(b"not a cache file")


@pytest.mark.parametrize("which, how", [("npz", "garbage"), ("npz", "truncate"), ("hull.bin", "flip"),
                                        ("hull.bin", "truncate"), ("mesh.bin", "flip"), ("mesh.bin", "garbage")])
def test_a_damaged_geometry_cache_is_ignored(robots, fresh, which, how):
    robot = robots["talos"]
    tr = sinusoid_trajectory(robot, MOTIONS["talos"], period=2.0, duration=2.0, rate=100.0)
    G.collision_model(robot, disk_cache=False)
    truth = _report(robot, tr, 0.0)
    G._CACHE.clear()
    G.collision_model(robot)
    (target,) = [p for p in (fresh / "geometry").iterdir() if p.name.endswith("." + which)]
    _damage(target, how)
    G._CACHE.clear()
    cm = G.collision_model(robot)
    assert _report(robot, tr, 0.0) == truth
    assert cm.n_pairs == len(cm.mesh.collisionPairs) == len(cm.hull.collisionPairs)
    # A rebuilt cache is usable again.
    G._CACHE.clear()
    G.collision_model(robot)
    assert _report(robot, tr, 0.0) == truth


def test_the_disk_key_follows_the_inputs(robots):
    g1, talos = robots["g1"], robots["talos"]
    k = G.disk_key(g1, G.find_srdf(g1))
    assert k == G.disk_key(g1, G.find_srdf(g1))
    assert k != G.disk_key(talos, G.find_srdf(talos))
    other = dataclasses.replace(g1, standing_q=np.asarray(g1.standing_q) + 0.01) \
        if dataclasses.is_dataclass(g1) else None
    if other is not None:
        assert G.disk_key(other, None) != k


# ------------------------------------------------------------------ key frames


def test_spline_equals_scipy_clamped_cubic():
    from scipy.interpolate import CubicSpline

    from mscript.keyframes import interpolate

    rng = np.random.default_rng(7)
    for _ in range(200):
        k = int(rng.integers(2, 40))
        kt = np.cumsum(rng.uniform(0.03, 1.0, k))
        kq = rng.normal(0.0, 1.5, (k, int(rng.integers(1, 6))))
        t = np.concatenate([np.linspace(kt[0] - 0.5, kt[-1] + 0.5, 400), kt])
        ours = interpolate(kt, kq, t)
        ref = CubicSpline(kt, kq, axis=0, bc_type="clamped")(np.clip(t, kt[0], kt[-1]))
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-11)


def test_spline_keyframes_import_no_scipy():
    code = ("import sys, numpy as np\n"
            "from mscript.keyframes.motion import interpolate\n"
            "interpolate(np.array([0., 1., 2.]), np.array([[0.], [1.], [0.5]]), np.linspace(0, 2, 9))\n"
            "print(any(m == 'scipy' or m.startswith('scipy.') for m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------------ retargeting cache


def test_a_cache_hit_needs_no_solver(tmp_path):
    from mscript.retarget.cache import load_path, save_path
    from mscript.retarget.path import JointPath

    path = JointPath(robot="g1", times=np.linspace(0, 1, 5), joint_names=("a", "b"), q=np.zeros((5, 2)),
                     limbs=("left_arm",), wrist_error={"left": np.zeros(5)}, elbow_error={"left": np.zeros(5)},
                     bound=np.zeros((5, 2), dtype=np.int8))
    save_path(path, tmp_path / "p.npz")
    code = ("import sys\n"
            "from mscript.retarget import Cache, JointPath\n"
            "from mscript.retarget.cache import load_path\n"
            f"p = load_path(__import__('pathlib').Path({str(tmp_path / 'p.npz')!r}))\n"
            "assert isinstance(p, JointPath)\n"
            "print('mscript.retarget.ik' in sys.modules, any(m.startswith('scipy') for m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    loaded = load_path(tmp_path / "p.npz")
    assert np.array_equal(loaded.q, path.q) and loaded.joint_names == path.joint_names


def test_jointpath_is_one_class_everywhere():
    import mscript.retarget as R
    import mscript.retarget.ik as ik
    import mscript.retarget.path as P

    assert R.JointPath is ik.JointPath is P.JointPath
    assert R.RetargetOptions is ik.RetargetOptions
    assert R.solve is ik.solve


# ------------------------------------------------------------------ the viewer's static scene


def _strip_uuids(obj):
    if isinstance(obj, dict):
        return {k: _strip_uuids(v) for k, v in obj.items() if k not in ("uuid", "geometry", "material")
                or not isinstance(v, str)}
    if isinstance(obj, list):
        return [_strip_uuids(v) for v in obj]
    return obj


def test_the_static_scene_cache_gives_the_same_scene(robots, monkeypatch, tmp_path):
    pytest.importorskip("meshcat")
    import umsgpack

    from mscript.validate import standing_trajectory
    from mscript.view import scene as S

    monkeypatch.setenv("MSCRIPT_CACHE", str(tmp_path / "cache"))
    robot = robots["talos"]
    tr = sinusoid_trajectory(robot, {"arm_left_4_joint": -1.0}, period=2.0, duration=2.0, rate=100.0)
    saved = dict(S._STATIC)
    S._STATIC.clear()
    try:
        fresh = S.build_scene(tr, robot)           # builds, writes the disk cache
        assert list((tmp_path / "cache" / "view").glob("talos-*.npz"))
        again = S.build_scene(tr, robot)           # in-process cache
        assert again.commands == fresh.commands
        S._STATIC.clear()
        from_disk = S.build_scene(tr, robot)       # disk cache
        assert from_disk.commands == fresh.commands
        S._STATIC.clear()
        monkeypatch.setattr(S, "_load_static", lambda file, key: None)
        rebuilt = S.build_scene(tr, robot)         # built again: new uuids, same content
        assert len(rebuilt.commands) == len(fresh.commands)
        for a, b in zip(rebuilt.commands, fresh.commands):
            assert _strip_uuids(umsgpack.unpackb(a)) == _strip_uuids(umsgpack.unpackb(b))
        for field in ("duration", "n_meshes", "n_animated", "mesh_bytes", "animation_bytes"):
            assert getattr(rebuilt, field) == getattr(fresh, field)
        np.testing.assert_array_equal(rebuilt.camera, fresh.camera)
        # A damaged disk entry is rebuilt.
        monkeypatch.undo()
        monkeypatch.setenv("MSCRIPT_CACHE", str(tmp_path / "cache"))
        (entry,) = (tmp_path / "cache" / "view").glob("talos-*.npz")
        entry.write_bytes(b"damaged")
        S._STATIC.clear()
        assert len(S.build_scene(standing_trajectory(robot, 1.0), robot).commands) == \
            len(S.build_scene(standing_trajectory(robot, 1.0), robot).commands)
    finally:
        S._STATIC.clear()
        S._STATIC.update(saved)
