"""Timing: where the check-and-lower loop lowers, and fastest mode's split grid (real g1 limits)."""

from __future__ import annotations

import numpy as np
import pytest

from mscript.timing import sample, time_segment, worst_ratios
from mscript.timing.parameterize import FASTEST_SPLIT, toppra_optimal_duration
from mscript.timing.pathtime import INTERIOR_POINTS, split_points


def elbow_wave(g1, limits):
    """A 2 s wave of the left elbow and shoulder at 30 Hz, from rest to rest."""
    t = np.arange(0, 2.0 + 1e-9, 1 / 30)
    q = np.tile(g1.standing_q, (len(t), 1)).astype(float)
    env = np.sin(np.pi * t / 2.0) ** 2
    q[:, limits.index("left_elbow_joint")] = 0.6 + 0.5 * env * np.sin(2 * np.pi * 1.5 * t)
    q[:, limits.index("left_shoulder_roll_joint")] = 0.3 + 0.2 * env * np.sin(2 * np.pi * 0.75 * t)
    return q, t


def lowered_points(timer, dt, k, exact_fails: bool):
    """The grid points whose caps one pretended failure of sample ``k`` lowers:
    by its exact jerk (``exact_fails``) or by a finite difference only."""
    idx = np.arange(timer.n_samples(dt) + 1)
    fake = np.zeros((3, len(idx)))
    fake[2, k] = 1.2
    exact = fake.copy() if exact_fails else np.zeros_like(fake)
    before = timer.sd_cap.copy(), timer.u_cap.copy()
    assert timer.lower(idx * dt, fake, 2 * dt, exact=exact)
    return np.flatnonzero((timer.sd_cap != before[0]) | (timer.u_cap != before[1]))


@pytest.mark.parametrize("centered", [True, False])
def test_a_sample_failing_by_its_exact_values_lowers_its_window_only(g1, limits, monkeypatch, centered):
    import mscript.timing.parameterize as parameterize

    monkeypatch.setattr(parameterize, "FASTEST_CENTERED", centered)
    q, t = elbow_wave(g1, limits)
    seg = time_segment(q, t, limits, fastest=True)
    assert seg.info["centered_window"] is centered
    dt = 0.01
    k = seg.evaluate.timer.n_samples(dt) // 2
    tk = k * dt
    own = lowered_points(seg.evaluate.timer.copy(), dt, k, exact_fails=True)
    fd = lowered_points(seg.evaluate.timer.copy(), dt, k, exact_fails=False)
    wide = seg.evaluate.timer.copy()
    idx = np.arange(wide.n_samples(dt) + 1)
    fake = np.zeros((3, len(idx)))
    fake[2, k] = 1.2
    before = wide.sd_cap.copy()
    assert wide.lower(idx * dt, fake, 2 * dt)  # no exact ratios: both sides widened, as before
    old = np.flatnonzero(wide.sd_cap != before)
    timer = seg.evaluate.timer
    tg = timer.t
    w = timer.w
    # the sample's window of reference time: [t - w, t] (trailing), [t - w / 2,
    # t + w / 2] (centred, in the body of the segment), bracketed by one grid
    # point either side
    lo, hi = (tk - 0.5 * w, tk + 0.5 * w) if centered else (tk - w, tk)
    if centered:
        assert timer.timing.half_width(np.array([tk]))[0][0] == 0.5 * w
    inside = np.flatnonzero((tg > lo) & (tg < hi))
    assert set(inside) <= set(own)
    assert len(own) <= len(inside) + 2
    assert tg[own].min() <= lo and tg[own].max() >= hi
    # a finite-difference failure reaches one sample before, two after
    assert set(own) < set(fd) <= set(old)
    assert tg[fd].min() < lo - 0.5 * dt and tg[fd].max() > hi + 1.5 * dt
    assert set(fd) < set(old)


def test_fastest_mode_plans_on_a_split_grid_and_stays_inside(g1, limits):
    q, t = elbow_wave(g1, limits)
    seg = time_segment(q, t, limits, fastest=True)
    traj = sample([seg], limits, 100.0)
    r = worst_ratios(traj, limits)
    assert all(v <= 1 + 1e-6 for v in r.values()), r
    grid = seg.evaluate.timer.grid
    # every interval of the refined grid split evenly in FASTEST_SPLIT
    assert FASTEST_SPLIT == 2
    d = np.diff(grid)
    assert np.allclose(d[0::2], d[1::2], rtol=1e-9, atol=1e-12)
    # no shorter than the v/a optimum on that same grid (no jerk limit)
    opt = toppra_optimal_duration(q, t, limits, solver="own", refined=True, subdivide=FASTEST_SPLIT)
    assert seg.duration >= opt
    # the same input, the same bytes (the incremental passes and checks included)
    again = sample([time_segment(q.copy(), t.copy(), limits, fastest=True)], limits, 100.0)
    for x, y in ((traj.q, again.q), (traj.qd, again.qd), (traj.qdd, again.qdd)):
        assert x.tobytes() == y.tobytes()


def test_split_points():
    assert np.array_equal(split_points(1), INTERIOR_POINTS)
    p2 = split_points(2)
    assert p2[0] == INTERIOR_POINTS[0] and p2[-1] == INTERIOR_POINTS[-1]
    # the split grid's points, mapped back onto the interval before the split, are the same set
    halves = np.concatenate([0.5 * p2[1:-1], 0.5 + 0.5 * p2[1:-1], [0.5]])
    assert np.allclose(np.sort(halves), INTERIOR_POINTS[1:-1])
    with pytest.raises(ValueError):
        split_points(3)
