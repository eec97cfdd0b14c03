"""Fastest mode's centred window (``CenteredTiming``), on real g1 limits and real demos."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mscript.timing.parameterize as parameterize
from conftest import assert_inside
from mscript.timing import sample, time_segment
from mscript.timing.pathtime import CENTERED_RAMP, CenteredTiming, SmoothTiming

DEMOS = Path(__file__).resolve().parents[1] / "library" / "demos"


@pytest.fixture(scope="module")
def demo_paths(g1):
    from mscript.demos import read_demo
    from mscript.retarget import retarget

    out = {}
    for name in ("heart", "introduce", "raise_left"):
        jp = retarget(read_demo(DEMOS / f"{name}.bvh"), g1)
        out[name] = (jp.q, jp.times)
    return out


def test_centred_state_derivatives_match_finite_differences(demo_paths, limits):
    # s, sd, sdd, sddd of the centred window are one another's derivatives,
    # in the ramps (where the width changes) and in the body alike
    q, t = demo_paths["raise_left"]
    seg = time_segment(q, t, limits, fastest=True)
    timing = seg.evaluate.timer.timing
    assert isinstance(timing, CenteredTiming)
    r = CENTERED_RAMP * timing.w
    T = timing.T
    e = 1e-6
    for lo, hi in ((1e-4, r), (r, T - r), (T - r, T - 1e-4)):
        tt = np.linspace(lo + 2 * e, hi - 2 * e, 401)
        up, dn = timing.state(tt + e), timing.state(tt - e)
        mid = timing.state(tt)
        for k in range(3):
            fd = (up[k] - dn[k]) / (2 * e)
            scale = np.abs(mid[k + 1]).max()
            # away from the reference's own sdd jumps (the window edges crossing
            # a grid point make sddd jump; sd and sdd are continuous)
            err = np.abs(fd - mid[k + 1])
            if k < 2:
                assert err.max() <= 1e-4 * scale, (k, lo, err.max(), scale)
            else:
                assert np.median(err) <= 1e-4 * scale, (k, lo, np.median(err), scale)


def test_centred_window_is_the_trailing_box_shifted_in_the_body(demo_paths, limits):
    q, t = demo_paths["heart"]
    timing = time_segment(q, t, limits, fastest=True).evaluate.timer.timing
    box = SmoothTiming(timing.grid, timing.sd, timing.t, timing.u, timing.w)
    r = CENTERED_RAMP * timing.w
    tt = np.linspace(r, timing.T - r, 997)
    for a, b in zip(timing.state(tt), box.state(tt + 0.5 * timing.w)):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())
    # the trailing box lasts T + w; the centred window T: it starts and ends
    # with the reference
    assert box.duration == pytest.approx(timing.T + timing.w)
    assert timing.duration == timing.T
    h = timing.half_width(np.array([0.0, 0.5 * r, r, timing.T - r, timing.T]))[0]
    assert h[0] == 0.0 and h[-1] == 0.0 and 0 < h[1] < 0.5 * timing.w and h[2] == h[3] == 0.5 * timing.w


@pytest.mark.parametrize("name", ["heart", "introduce", "raise_left"])
def test_fastest_mode_is_shorter_with_the_centred_window_and_stays_inside(demo_paths, limits, monkeypatch, name):
    q, t = demo_paths[name]
    seg = time_segment(q, t, limits, fastest=True)
    assert seg.info["centered_window"]
    traj = sample([seg], limits, 100.0)
    assert_inside(traj, limits)
    # the output starts and ends at the first and last posture
    assert np.abs(traj.q[0] - np.clip(q[0], limits.q_min, limits.q_max)).max() < 1e-12
    assert np.abs(traj.q[-1] - np.clip(q[-1], limits.q_min, limits.q_max)).max() < 1e-12
    # s(t) does not run backwards anywhere (dense), and time_of inverts it
    timing = seg.evaluate.timer.timing
    tt = np.linspace(0.0, timing.T, 20001)
    s, sd, _, _ = timing.state(tt)
    assert sd.min() >= 0.0 and np.all(np.diff(s) >= -1e-12)
    probe = np.linspace(timing.grid[0], timing.grid[-1], 50)[1:-1]
    assert np.abs(timing.state(timing.time_of(probe))[0] - probe).max() < 1e-9
    # other control rates check (and lower a copy) the same way
    for rate in (50.0, 200.0):
        assert_inside(sample([seg], limits, rate), limits)
    # between the samples, in the ramps (first and last 50 ms), the jerk the
    # samples do not see: with default mode's first caps it stays near the
    # trailing window's (the u cap follows the half-width): measured 1.4-1.6x
    # the limit at 4 kHz on these demos, 2.1-2.9x without that cap; fastest
    # mode's looser first caps (FASTEST_JERK_SHARE, FASTEST_U_SHARE) leave
    # more to the checks of the samples: 3.2-4.0x, and 5.7x on raise_left,
    # where the shorter ramp of FASTEST_ALTERNATIVE_RAMPS wins (docs/timing.md)
    def ramp_jerk(segment):
        tim = segment.evaluate.timer
        tt = np.linspace(0.0, tim.timing.T, int(tim.timing.T * 4000) + 1)
        tt = tt[(tt < 0.05) | (tt > tim.timing.T - 0.05)]
        return (np.abs(tim.analytic(tt)[3]) / tim.j_max[:, None]).max()

    assert ramp_jerk(seg) <= 6.0
    with monkeypatch.context() as m:
        m.setattr(parameterize, "FASTEST_JERK_SHARE", 1.0)
        m.setattr(parameterize, "FASTEST_U_SHARE", 1.0)
        m.setattr(parameterize, "FASTEST_ALTERNATIVE_RAMPS", ())
        assert ramp_jerk(time_segment(q, t, limits, fastest=True)) <= 2.0
    # measured (docs/timing.md): 0.7-1.4% shorter than the trailing window on
    # these three demos (it lasts T + w, w = 0.02 s)
    monkeypatch.setattr(parameterize, "FASTEST_CENTERED", False)
    trailing = time_segment(q, t, limits, fastest=True)
    assert not trailing.info["centered_window"]
    assert seg.duration <= trailing.duration - 0.01


def test_falls_back_to_the_trailing_window(demo_paths, limits, monkeypatch):
    def refuse(self):
        raise ArithmeticError("pretend the centred window runs backwards")

    monkeypatch.setattr(CenteredTiming, "check_monotone", refuse)
    q, t = demo_paths["raise_left"]
    seg = time_segment(q, t, limits, fastest=True)
    assert not seg.info["centered_window"]
    assert seg.duration == pytest.approx(seg.evaluate.timer.timing.T + seg.evaluate.timer.w)
    assert_inside(sample([seg], limits, 100.0), limits)


def test_default_mode_keeps_the_trailing_window(demo_paths, limits):
    q, t = demo_paths["raise_left"]
    seg = time_segment(q, t, limits)
    timer = seg.evaluate.timer
    assert not seg.info["centered_window"] and type(timer.timing) is SmoothTiming
    assert seg.duration == timer.timing.T + timer.w


@pytest.mark.parametrize("name", ["heart", "raise_left"])
def test_fastest_mode_leaves_more_to_the_checks(demo_paths, limits, monkeypatch, name):
    """Fastest mode's looser first caps (FASTEST_JERK_SHARE, FASTEST_U_SHARE):
    shorter than with default mode's shares, every sample still inside."""
    from mscript.timing.pathtime import JERK_SHARE, U_SHARE

    q, t = demo_paths[name]
    seg = time_segment(q, t, limits, fastest=True)
    assert_inside(sample([seg], limits, 100.0), limits)
    assert_inside(sample([seg], limits, 200.0), limits)
    monkeypatch.setattr(parameterize, "FASTEST_JERK_SHARE", JERK_SHARE)
    monkeypatch.setattr(parameterize, "FASTEST_U_SHARE", U_SHARE)
    tight = time_segment(q, t, limits, fastest=True)
    # measured (docs/timing.md): heart 2.3928 -> 2.3558 s, raise_left 1.2401 -> 1.2350 s
    assert seg.duration <= tight.duration * 0.998


@pytest.mark.parametrize("name", ["heart", "raise_left"])
def test_fastest_mode_keeps_the_shortest_of_its_ramps(demo_paths, limits, monkeypatch, name):
    """On a short segment fastest mode also plans with FASTEST_ALTERNATIVE_RAMPS
    and keeps the shortest whole plan, every sample inside; on raise_left
    the shorter ramp wins (1.2350 -> 1.2237 s, measured), on heart the default."""
    q, t = demo_paths[name]
    seg = time_segment(q, t, limits, fastest=True)
    assert_inside(sample([seg], limits, 100.0), limits)
    durations = {}
    for ramp in (CENTERED_RAMP,) + parameterize.FASTEST_ALTERNATIVE_RAMPS:
        with monkeypatch.context() as m:
            m.setattr(parameterize, "FASTEST_ALTERNATIVE_RAMPS", ())
            import mscript.timing.pathtime as pathtime

            m.setattr(pathtime, "CENTERED_RAMP", ramp)
            durations[ramp] = time_segment(q, t, limits, fastest=True).duration
    assert seg.duration == pytest.approx(min(durations.values()), abs=1e-12)
    assert seg.evaluate.timer.timing.ramp == pytest.approx(min(durations, key=durations.get) * seg.evaluate.timer.w)
    if name == "raise_left":
        assert durations[1.5] < durations[CENTERED_RAMP]
