"""Shared paths for the tests.

The real demos live in ``../shared/demos`` beside the checkout; tests that
need them fail (never skip) when they are missing, because CI always has them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DEMOS = SHARED / "demos"
GOLDEN = REPO / "tests" / "golden"


@pytest.fixture(scope="session")
def shared_demos() -> Path:
    assert DEMOS.is_dir(), f"the real demos must be at {DEMOS} (../shared/demos beside the checkout)"
    return DEMOS


@pytest.fixture(scope="session")
def g1():
    """The Unitree G1 robot (:func:`mscript.robots.load_robot`), shared by the tests that only read it."""
    from mscript.robots import load_robot

    return load_robot("g1")


@pytest.fixture(scope="session")
def limits(g1):
    """G1's timing limits (:meth:`mscript.timing.Limits.from_robot`)."""
    from mscript.timing import Limits

    return Limits.from_robot(g1)


def language_md_scripts() -> list[tuple[str, str]]:
    """The example scripts of ``../shared/spec/LANGUAGE.md``: (name, text)."""
    import re

    path = SHARED / "spec" / "LANGUAGE.md"
    assert path.is_file(), f"missing {path}"
    text = path.read_text(encoding="utf-8")
    examples = text.split("## Example scripts", 1)[1]
    out = []
    for m in re.finditer(r"`([a-z_]+\.motion)`[^`]*?```\n(.*?)```", examples, re.S):
        out.append((m.group(1), m.group(2)))
    return out


def assert_inside(traj, limits) -> None:
    """Every sample of a timed trajectory within the position, velocity,
    acceleration and jerk limits, at rest at both ends (the timing tests)."""
    import numpy as np

    from mscript.timing import check_limits, worst_ratios

    bad = check_limits(traj, limits)
    assert not bad, [str(v) for v in bad[:5]]
    r = worst_ratios(traj, limits)
    assert all(v <= 1 + 1e-6 for v in r.values()), r
    for a in (traj.qd[0], traj.qdd[0], traj.qd[-1], traj.qdd[-1]):
        assert np.all(a == 0)
