"""Composition on a real robot with the bundled demos: pieces, holds,
retiming, together, and undriven joints keeping their posture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mscript import check_text
from mscript.compose import BuildContext, fill, flatten
from mscript.retarget import Cache
from mscript.semantics.lower import lower_script


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return Cache(tmp_path_factory.mktemp("cache"))


def pieces_of(text: str, robot, cache, tmp_path: Path):
    checked = check_text(text, str(tmp_path / "x.motion"))
    ctx = BuildContext(robot=robot, cache=cache)
    return fill(flatten(lower_script(checked), ctx), robot.standing_q), ctx


HEAD = ('robot g1\naction up from "demos/raise_left.bvh" using left arm\n'
        'action shake from "demos/handshake.bvh" using right arm\n')


def test_sequence_hold_and_undriven_joints(g1, cache, tmp_path) -> None:
    ps, _ = pieces_of(HEAD + "behaviour b:\n    up\n    hold 1s\n    shake\nplay b\n", g1, cache, tmp_path)
    assert [p.hold for p in ps] == [False, True, False]
    up, hold, shake = ps
    left = list(g1.limbs["left_arm"])
    right = list(g1.limbs["right_arm"])
    assert up.driven[left].all() and not up.driven[right].any()
    # the right arm waits at standing while the left one raises
    assert np.allclose(up.q[:, right], g1.standing_q[right])
    # the hold keeps the end posture; the left arm stays up during the shake
    assert np.allclose(hold.q, up.q[-1])
    assert np.allclose(shake.q[:, left], up.q[-1, left])
    assert hold.duration == pytest.approx(1.0)
    # the raise really raises something
    assert np.ptp(up.q[:, left], axis=0).max() > 0.5


def test_retiming(g1, cache, tmp_path) -> None:
    (base,), _ = pieces_of(HEAD + "play up\n", g1, cache, tmp_path)
    (fast,), _ = pieces_of(HEAD + "play up speed 200%\n", g1, cache, tmp_path)
    (slow,), _ = pieces_of(HEAD + "play up lasting 5s\n", g1, cache, tmp_path)
    (back,), _ = pieces_of(HEAD + "play up reversed\n", g1, cache, tmp_path)
    assert fast.duration == pytest.approx(base.duration / 2)
    assert slow.duration == pytest.approx(5.0)
    assert np.allclose(back.q, base.q[::-1]) and back.times[0] == 0.0
    rep, _ = pieces_of(HEAD + "play up repeat 3\n", g1, cache, tmp_path)
    assert len(rep) == 3


def test_together_merges_disjoint_limbs(g1, cache, tmp_path) -> None:
    ps, _ = pieces_of(HEAD + "behaviour b:\n    together:\n        up\n        shake\nplay b\n",
                      g1, cache, tmp_path)
    (both,) = ps
    (up,), _ = pieces_of(HEAD + "play up\n", g1, cache, tmp_path)
    (shake,), _ = pieces_of(HEAD + "play shake\n", g1, cache, tmp_path)
    left, right = list(g1.limbs["left_arm"]), list(g1.limbs["right_arm"])
    assert both.driven[left].all() and both.driven[right].all()
    assert both.duration == pytest.approx(max(up.duration, shake.duration), abs=0.05)
    # the shorter one holds its last posture
    short = up if up.duration < shake.duration else shake
    cols = left if short is up else right
    assert np.allclose(both.q[-1, cols], short.q[-1, cols], atol=1e-9)


def test_mirror_drives_the_other_arm(g1, cache, tmp_path) -> None:
    (m,), _ = pieces_of(HEAD + "play up mirror\n", g1, cache, tmp_path)
    left, right = list(g1.limbs["left_arm"]), list(g1.limbs["right_arm"])
    assert m.driven[right].all() and not m.driven[left].any()
    assert np.ptp(m.q[:, right], axis=0).max() > 0.5
    assert np.allclose(m.q[:, left], g1.standing_q[left])


def test_robot_without_a_head_warns_once(g1, cache, tmp_path) -> None:
    text = 'robot g1\naction a from "demos/wave.bvh"\naction b from "demos/raise_left.bvh"\nbehaviour x:\n    a\n    b\nplay x\n'
    _, ctx = pieces_of(text, g1, cache, tmp_path)
    heads = [w for w in ctx.warnings if "head" in w.message]
    assert len(heads) == 1 and heads[0].span.line == 2


def test_trim_past_the_end_warns(g1, cache, tmp_path) -> None:
    text = 'robot g1\naction a from "demos/raise_left.bvh" using left arm trim 1s..30s\nplay a\n'
    (p,), ctx = pieces_of(text, g1, cache, tmp_path)
    assert any("lasts only" in w.message for w in ctx.warnings)
    assert p.duration < 2.0


def test_stochastic_motion_lasts_what_was_asked(tmp_path) -> None:
    import mscript

    text = ('robot g1\nstochastic jabs for 12s:\n    learn from "demos/boxing.bvh"\n    seed 3\n'
            'play jabs\n')
    interp = mscript.Interpreter(robot="g1", collision=False)
    traj = interp.run_text(text, str(tmp_path / "x.motion"))
    gen = next(iv for iv in traj.source_map if iv.label == "jabs")
    # the generated piece itself: as long as asked, even where the limits slow the walk down
    assert 12.0 * 0.9 <= gen.end - gen.start <= 12.0 * 1.1
    again = interp.run_text(text, str(tmp_path / "x.motion"))
    assert np.array_equal(again.q, traj.q)  # same seed, same motion


def test_generated_piece_cut_to_length_both_ways() -> None:
    """The cut of a slowed-down generated walk lands within 2% of the length
    asked even where the slow-down is not uniform along the walk (here the
    first half plays 3x slower than demonstrated, the rest at tempo), and
    takes key frames back when a first estimate came out short."""
    from types import SimpleNamespace

    from mscript.compose import Piece
    from mscript.compose.timed import _to_length

    times = np.linspace(0.0, 60.0, 241)
    q = np.zeros((241, 2))

    def timed(qk, tk, limits, **kw):      # timed duration: 3x on [0, 20] s, 1x after
        span = tk[-1] - tk[0]
        return SimpleNamespace(duration=3.0 * min(span, 20.0) + max(span - 20.0, 0.0), n=len(tk))

    piece = Piece(times=times, q=q, driven=np.ones(2, bool), label="walk", keyframes=True, target=60.0)
    seg, qk = _to_length(timed(q, times, None), times, q, piece, None, False, timed)
    assert abs(seg.duration - 60.0) <= 0.02 * 60.0
    assert len(qk) == seg.n < len(times)
    # a walk already short enough is kept whole
    short = Piece(times=times, q=q, driven=np.ones(2, bool), label="walk", keyframes=True, target=200.0)
    seg2, qk2 = _to_length(timed(q, times, None), times, q, short, None, False, timed)
    assert len(qk2) == len(times) and seg2.duration == 100.0


def test_edit_warnings_point_at_the_edit_and_survive_a_cache_hit(g1, tmp_path) -> None:
    """An edit held back from the body, and joints it holds at a limit, are
    warned about at the edit's line; a second build from the cache says the
    same, at the edit's line in the script as it is now."""
    cache = Cache(tmp_path / "cache")
    text = ('robot g1\naction inf from "demos/infinity.bvh" using left arm\n'
            'play inf rotate -30deg\n')
    _, first = pieces_of(text, g1, cache, tmp_path)
    body = [w for w in first.warnings if "into the body" in w.message]
    limits = [w for w in first.warnings if "held at its lower limit" in w.message]
    assert body and limits
    assert all(w.span.line == 3 and w.span.column == 10 for w in body + limits)
    assert list(cache.folder.glob("retarget/*.warnings.json"))
    moved = text.replace("play inf", "\n\nplay inf")
    _, second = pieces_of(moved, g1, cache, tmp_path)
    again = [(w.message, w.span.line) for w in second.warnings]
    assert again == [(w.message, w.span.line + 2) for w in first.warnings]
