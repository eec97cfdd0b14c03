"""Fuzzing the readers: random truncations and corruptions of real clips must
either read (to finite positions) or raise DemoError — never anything else."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mscript.demos import Demo, read_demo, write_wearable_csv
from mscript.errors import DemoError

DEMOS = Path(__file__).resolve().parents[1].parent / "shared" / "demos"
#: examples per source; raise it for a deeper local run (1500 per source passed at writing)
FUZZ_EXAMPLES = int(os.environ.get("MSCRIPT_FUZZ_EXAMPLES", "40"))


def _wearable_sample() -> bytes:
    import tempfile

    n = 20
    t = np.arange(n) / 30.0
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    sh = {"l": np.tile([0, 0.18, 1.4], (n, 1)), "r": np.tile([0, -0.18, 1.4], (n, 1))}
    wr = {s: sh[s] - [0, 0, 0.56] for s in "lr"}
    with tempfile.TemporaryDirectory() as d:
        p = write_wearable_csv(Path(d) / "w.csv", t, sh, wr, {"l": eye, "r": eye},
                               {"l": (0.3, 0.26), "r": (0.3, 0.26)}, neck_angles=np.zeros((n, 3)),
                               flex=np.zeros((n, 2)))
        return p.read_bytes()


def _head_lines(path: Path, n: int) -> bytes:
    return b"".join(path.read_bytes().splitlines(keepends=True)[:n])


SOURCES = {
    "bandai.bvh": lambda: (DEMOS / "bandai2/dataset-2_raise-up-both-hands_normal_001.bvh").read_bytes(),
    "xia.bvh": lambda: (DEMOS / "deepmotionediting-xia/depressed_18_000.bvh").read_bytes(),
    "cmu.bvh": lambda: _head_lines(DEMOS / "cmu-bvh11/131_01.bvh", 300),  # mixed line endings, 3dsMax names
    "xsens.bvh": lambda: (DEMOS / "xsens-blender-mvnx-io/test_mocap.bvh").read_bytes(),
    "take.mvnx": lambda: (DEMOS / "xsens-blender-mvnx-io/test_mocap.mvnx").read_bytes(),
    "positions.csv": lambda: _head_lines(DEMOS / "emokine-csv/positionExample.csv", 120),
    "wearable.csv": _wearable_sample,
}
_cache: dict[str, bytes] = {}


def source(name: str) -> bytes:
    if name not in _cache:
        _cache[name] = SOURCES[name]()
    return _cache[name]


NASTY = [b"nan", b"NaN", b"inf", b"-inf", b"1e999", b"", b"-", b"}", b"{", b"x", b"0x1F", b"1,5", b"\xff\xfe",
         b"\x00", b"</frame>", b"<frame>", b"\r", b"\n", b"MOTION", b"JOINT", b"End Site", b"CHANNELS 6", b"#"]


@st.composite
def mutations(draw, size: int):
    kind = draw(st.sampled_from(["truncate", "bytes", "delete_line", "dup_line", "token", "drop_char"]))
    pos = draw(st.integers(0, max(size - 1, 0)))
    if kind == "bytes":
        return kind, pos, draw(st.binary(min_size=1, max_size=8))
    if kind == "token":
        return kind, pos, draw(st.sampled_from(NASTY))
    return kind, pos, b""


def mutate(data: bytes, muts) -> bytes:
    for kind, pos, payload in muts:
        pos = min(pos, max(len(data) - 1, 0))
        if kind == "truncate":
            data = data[:pos]
        elif kind == "bytes":
            data = data[:pos] + payload + data[pos + len(payload):]
        elif kind in ("delete_line", "dup_line"):
            start = data.rfind(b"\n", 0, pos) + 1
            end = data.find(b"\n", pos)
            end = len(data) if end < 0 else end + 1
            line = data[start:end]
            data = data[:start] + (line + line if kind == "dup_line" else b"") + data[end:]
        elif kind == "token":
            # replace the whitespace/comma-delimited token around pos
            seps = b" \t,\n\r<>"
            start = pos
            while start > 0 and data[start - 1] not in seps:
                start -= 1
            end = pos
            while end < len(data) and data[end] not in seps:
                end += 1
            data = data[:start] + payload + data[end:]
        elif kind == "drop_char":
            for ch in b"{}<>":
                k = data.find(bytes([ch]), pos)
                if k >= 0:
                    data = data[:k] + data[k + 1:]
                    break
    return data


def check(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    try:
        demo = read_demo(path)
    except DemoError as exc:
        text = exc.render()
        assert isinstance(text, str) and exc.message
        if exc.span is not None:
            assert exc.span.file == str(path) or exc.span.file.endswith(".toml")
            assert exc.span.line >= 1 and exc.span.column >= 1
        return
    assert isinstance(demo, Demo)
    assert demo.n_frames >= 1 and np.isfinite(demo.positions).all()
    assert np.isfinite(demo.times).all() and (np.diff(demo.times) > 0).all()


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def test_sources_are_present():
    for name in SOURCES:
        assert source(name), name


@pytest.mark.parametrize("name", sorted(SOURCES))
@settings(max_examples=FUZZ_EXAMPLES, deadline=1000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_corrupted_files_raise_only_demo_errors(fuzz_dir, name, data):
    original = source(name)
    muts = data.draw(st.lists(mutations(len(original)), min_size=1, max_size=3))
    check(fuzz_dir / name, mutate(original, muts))


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_every_truncation_point_class(fuzz_dir, name):
    """Deterministic sweep: 25 evenly spaced truncations of each source."""
    original = source(name)
    for cut in np.linspace(0, len(original) - 1, 25).astype(int):
        check(fuzz_dir / name, original[:cut])
