"""The stochastic motion model: Gaussian ART, the transition graph, generation (paper 5.2, 6.2)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from mscript.errors import MscriptError
from mscript.models import GaussianART, generate, generate_motion, learn, merge_repeats, resolve_seed, verbatim_run
from mscript.models.command import add_arguments, graph_figure, run

D = 6
A, B, C = np.zeros(D), np.full(D, 1.0), np.r_[np.full(3, -1.0), np.full(3, 1.0)]
SETTINGS = dict(vigilance=0.5, gamma=0.2)


def postures(labels: str, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """``(len(labels), D)`` postures A, B, C (rad) with optional Gaussian noise."""
    base = {"A": A, "B": B, "C": C}
    q = np.array([base[c] for c in labels])
    return q + noise * np.random.default_rng(seed).standard_normal(q.shape)


def source(labels: str, dt: float = 0.5, noise: float = 0.0, seed: int = 0):
    return np.arange(len(labels)) * dt, postures(labels, noise, seed)


def long_source(n: int = 120, seed: int = 3):
    """A random A/B/C walk with varied intervals and a little posture noise."""
    rng = np.random.default_rng(seed)
    labels = "".join(rng.choice(list("ABC"), n))
    times = np.cumsum(np.r_[0.0, rng.uniform(0.2, 0.8, n - 1)])
    return times, postures(labels, 0.02, seed)


# --- Gaussian ART ---------------------------------------------------------


def test_art_clusters_separated_postures() -> None:
    x = postures("ABACAB", noise=0.01)
    c = GaussianART(0.5, 0.2).fit(x)
    assert c.k == 3
    assert c.labels.tolist() == [0, 1, 0, 2, 0, 1]
    assert c.counts.tolist() == [3, 2, 1]
    np.testing.assert_allclose(c.means[0], x[[0, 2, 4]].mean(axis=0))
    # Williamson's variance: (gamma^2 + sum of squared deviations from the running mean) / n.
    assert np.all(c.variances[2] == 0.2 ** 2)
    assert np.all(c.variances[0] < 0.2 ** 2)


def test_art_is_deterministic_and_read_only() -> None:
    x = long_source()[1]
    a, b = GaussianART(0.3, 0.2).fit(x), GaussianART(0.3, 0.2).fit(x)
    for f in ("means", "variances", "counts", "labels"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
        assert not getattr(a, f).flags.writeable


def test_higher_vigilance_more_clusters() -> None:
    x = np.random.default_rng(0).uniform(-1, 1, (200, 4))
    ks = [GaussianART(v, 0.3).fit(x).k for v in (0.01, 0.1, 0.4, 0.8)]
    assert ks == sorted(ks) and ks[0] < ks[-1]


def test_art_choice_prefers_the_likelier_category() -> None:
    # Two categories both match the last sample; it goes to the one with the larger count-weighted likelihood.
    x = np.array([[0.0], [0.0], [0.0], [0.5], [0.25]])
    c = GaussianART(0.05, 0.2).fit(x)
    assert c.k == 2 and c.labels[-1] == 0
    assert c.predict(x).tolist() == c.labels.tolist()


def test_art_rejects_bad_settings() -> None:
    for kw in ({"vigilance": 0.0, "gamma": 0.1}, {"vigilance": 1.5, "gamma": 0.1}, {"vigilance": 0.5, "gamma": 0.0},
               {"vigilance": 0.5, "gamma": 0.1, "sigma_min": 0.2}):
        with pytest.raises(MscriptError):
            GaussianART(**kw)
    with pytest.raises(MscriptError):
        GaussianART(0.5, 0.1).fit(np.zeros((0, 3)))


# --- learning the graph ---------------------------------------------------


def test_transition_probabilities_by_hand() -> None:
    m = learn([source("ABACAB")], **SETTINGS)
    a, b, c = 0, 1, 2
    assert m.sequences[0].tolist() == [a, b, a, c, a, b]
    assert m.counts.tolist() == [[0, 2, 1], [1, 0, 0], [1, 0, 0]]
    np.testing.assert_allclose(m.transitions, [[0, 2 / 3, 1 / 3], [1, 0, 0], [1, 0, 0]])
    assert m.start.tolist() == [1.0, 0.0, 0.0]
    assert m.ends.tolist() == [0, 1, 0]
    assert sorted(m.intervals) == [(a, b), (a, c), (b, a), (c, a)]
    assert m.intervals[(a, b)].tolist() == [0.5, 0.5]
    assert m.populations.tolist() == [3, 2, 1]
    np.testing.assert_allclose(m.walk.sum(axis=1), 1.0)


def test_intervals_per_edge_and_several_sources() -> None:
    s1 = (np.array([0.0, 1.0, 1.5, 3.5]), postures("ABAB"))
    s2 = (np.array([0.0, 0.25]), postures("CA"))
    m = learn([s1, s2], **SETTINGS)
    a, b, c = 0, 1, 2
    assert m.intervals[(a, b)].tolist() == [1.0, 2.0]
    assert m.intervals[(b, a)].tolist() == [0.5]
    assert m.intervals[(c, a)].tolist() == [0.25]
    np.testing.assert_allclose(m.start, [0.5, 0.0, 0.5])
    assert [s.tolist() for s in m.sequences] == [[a, b, a, b], [c, a]]


def test_keyframe_motion_like_sources() -> None:
    class Keys:  # what mscript.keyframes.KeyframeMotion offers
        times = np.arange(4) * 0.5
        q = postures("ABAB")
        joint_names = tuple(f"j{i}" for i in range(D))

    m = learn([Keys()], **SETTINGS)
    assert m.joint_names == Keys.joint_names and m.k == 2


def test_learn_rejects_bad_sources() -> None:
    with pytest.raises(MscriptError):
        learn([], **SETTINGS)
    with pytest.raises(MscriptError, match="strictly"):
        learn([(np.array([0.0, 1.0, 1.0]), postures("ABA"))], **SETTINGS)
    with pytest.raises(MscriptError, match="two key frames"):
        learn([(np.array([0.0]), postures("A"))], **SETTINGS)
    with pytest.raises(MscriptError, match="joints"):
        learn([source("AB"), (np.arange(2.0), np.zeros((2, 3)))], **SETTINGS)
    with pytest.raises(MscriptError, match="dead-end"):
        learn([source("AB")], dead_end="loop", **SETTINGS)


# --- generation -----------------------------------------------------------


def test_same_seed_same_motion_bit_for_bit() -> None:
    m = learn([long_source()], **SETTINGS)
    a = generate(m, 30.0, 1234)
    b = generate(m, 30.0, 1234)
    for x, y in zip(a, b):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
    # A model learned again from the same sources gives the same motion too.
    c = generate(learn([long_source()], **SETTINGS), 30.0, 1234)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, c))


def test_different_seeds_different_motions() -> None:
    m = learn([long_source()], **SETTINGS)
    motions = [generate(m, 30.0, s) for s in range(5)]
    ids = {tuple(g[2].tolist()) for g in motions}
    assert len(ids) == 5
    assert not np.array_equal(motions[0][1][:5], motions[1][1][:5])


def test_no_seed_means_a_fresh_printable_one() -> None:
    m = learn([long_source()], **SETTINGS)
    g1, g2 = generate_motion(m, 5.0), generate_motion(m, 5.0)
    assert isinstance(g1.seed, int) and g1.seed != g2.seed
    again = generate_motion(m, 5.0, g1.seed)
    assert again.postures.tobytes() == g1.postures.tobytes()
    assert resolve_seed(7) == 7
    with pytest.raises(MscriptError):
        resolve_seed(-1)


def test_durations_reach_the_requested_one() -> None:
    m = learn([long_source()], **SETTINGS)
    for duration in (0.1, 3.0, 60.0):
        times, q, ids = generate(m, duration, 5)
        assert times[0] == 0.0 and np.all(np.diff(times) > 0)
        # The last visit (its key frames: the demonstrated run's) is the first to reach the duration.
        first_of_last = int(np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])[-1])
        assert times[-1] >= duration and (first_of_last == 0 or times[first_of_last - 1] < duration)
        assert len(times) == len(q) == len(ids)
        # Intervals: observed ones, or longer when the drawn postures are further apart than that allows.
        assert np.all(np.diff(times) >= m.all_intervals.min() - 1e-12)


def test_postures_inside_joint_limits_and_demonstrated_range() -> None:
    times, q = long_source()
    lower, upper = np.full(D, -0.8), np.full(D, 2.0)  # tighter than the demo on the low side
    m = learn([(times, q)], vigilance=0.5, gamma=0.5, lower=lower, upper=upper)
    qmin, qmax = q.min(axis=0), q.max(axis=0)
    for seed in range(10):
        _, g, _ = generate(m, 60.0, seed)
        assert np.all(g >= np.maximum(lower, qmin)) and np.all(g <= np.minimum(upper, qmax))
    # Limits given to generate() override the model's.
    _, g, _ = generate(m, 20.0, 0, lower=np.full(D, -0.5), upper=np.full(D, 0.5))
    assert np.all(np.abs(g) <= 0.5)
    # Joints that never move are generated at their one value.
    q2 = q.copy()
    q2[:, 0] = 0.3
    _, g, _ = generate(learn([(times, q2)], **SETTINGS), 20.0, 0)
    assert np.all(g[:, 0] == 0.3)


def test_dead_end_is_left() -> None:
    # A, B, C: C has no outgoing transition.
    for policy, expected in (("restart", 0), ("nearest", None)):
        m = learn([source("ABC")], dead_end=policy, **SETTINGS)
        assert m.dead_ends.tolist() == [2]
        assert m.walk[2].sum() == 1.0 and m.walk[2, 2] == 0.0
        if expected is not None:
            assert m.walk[2, expected] == 1.0
        else:  # the live cluster whose mean is nearest to C's
            near = int(np.argmin([np.sum((C - A) ** 2), np.sum((C - B) ** 2)]))
            assert m.walk[2, near] == 1.0
        g = generate_motion(m, 20.0, 0)
        assert g.times[-1] >= 20.0 and len(g.visits) > 10
        assert np.all(g.visits[1:][g.visits[:-1] == 2] != 2)


def test_end_of_source_trap_is_left() -> None:
    # The source ends with a pose that only repeats itself: the walk must not stay there for ever.
    # Merged, CCCC is one visit with a dwell: C is a dead end and is always left.
    m = learn([source("ABABACCCC")], **SETTINGS)
    assert m.sequences[0].tolist() == [0, 1, 0, 1, 0, 2]
    assert m.dead_ends.tolist() == [2] and m.counts[2].tolist() == [0, 0, 0]
    assert m.dwells[2].tolist() == [1.5] and m.walk[2, 0] == pytest.approx(1.0)
    g = generate_motion(m, 300.0, 1)
    assert np.count_nonzero(g.visits == 0) > 0.2 * len(g.visits)


def test_transition_frequencies_match_the_graph() -> None:
    m = learn([long_source(300)], **SETTINGS)
    ids = generate_motion(m, 3000.0, 11, max_verbatim=None).visits
    counts = np.zeros((m.k, m.k))
    np.add.at(counts, (ids[:-1], ids[1:]), 1)
    rows = counts.sum(axis=1)
    freq = counts / rows[:, None]
    tv = 0.5 * np.abs(freq - m.walk).sum(axis=1)
    assert float((tv * rows).sum() / rows.sum()) < 0.06  # sampling noise of ~6000 transitions
    assert np.all(counts[m.walk == 0] == 0)


def test_start_cluster_and_bad_arguments() -> None:
    m = learn([source("ABACAB")], **SETTINGS)
    assert generate(m, 2.0, 0, start=2)[2][0] == 2
    assert generate(m, 2.0, 0)[2][0] == 0  # the start distribution: A
    for bad in (dict(duration_s=0.0), dict(duration_s=1.0, start=7)):
        with pytest.raises(MscriptError):
            generate(m, seed=0, **bad)
    with pytest.raises(MscriptError, match="outside the joint limits"):
        generate(m, 1.0, 0, lower=np.full(D, 5.0), upper=np.full(D, 6.0))


# --- the graph picture ----------------------------------------------------


def test_graph_figure(tmp_path) -> None:
    pytest.importorskip("matplotlib")
    m = learn([source("ABACAB"), source("CCB")], **SETTINGS)
    out = graph_figure(m, tmp_path / "g.png")
    assert out.stat().st_size > 5000 and out.read_bytes()[:4] == b"\x89PNG"


def test_graph_command_on_a_demo(tmp_path, shared_demos) -> None:
    pytest.importorskip("matplotlib")
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    out = tmp_path / "punch.png"
    args = parser.parse_args([str(shared_demos / "bandai1" / "dataset-1_punch_normal_001.bvh"),
                              "--robot", "g1", "-o", str(out)])
    assert run(args) == 0 and out.stat().st_size > 5000
    with pytest.raises(MscriptError, match="interpreter"):
        run(parser.parse_args(["boxing.motion", "boxing", "-o", str(out)]))
    with pytest.raises(MscriptError, match="--robot"):
        run(parser.parse_args([str(shared_demos / "bandai1" / "dataset-1_punch_normal_001.bvh"), "-o", str(out)]))


# --- merged repeats, the verbatim limit, real clips and the stdlib ---------


def test_repeats_merged_into_visits_by_hand() -> None:
    # A A B B B A C C: key frames 0..7 at 0.5 s; visits A(0-1) B(2-4) A(5) C(6-7).
    m = learn([source("AABBBACC")], **SETTINGS)
    a, b, c = 0, 1, 2
    assert m.keyframe_sequences[0].tolist() == [a, a, b, b, b, a, c, c]
    assert m.sequences[0].tolist() == [a, b, a, c]
    assert m.counts.tolist() == [[0, 1, 1], [1, 0, 0], [0, 0, 0]]
    np.testing.assert_allclose(m.transitions, [[0, 0.5, 0.5], [1, 0, 0], [0, 0, 0]])
    assert np.trace(m.counts) == 0
    assert m.dwells[a].tolist() == [0.5, 0.0] and m.dwells[b].tolist() == [1.0] and m.dwells[c].tolist() == [0.5]
    # Interval: from the last key frame of a visit to the first of the next.
    assert m.intervals[(a, b)].tolist() == [0.5] and m.intervals[(b, a)].tolist() == [0.5]
    assert m.populations.tolist() == [3, 3, 2] and m.visits.tolist() == [2, 1, 1]
    assert m.dead_ends.tolist() == [c] and m.walk[c, a] == 1.0
    st, first, last = merge_repeats(np.array([3, 3, 1]))
    assert st.tolist() == [3, 1] and first.tolist() == [0, 2] and last.tolist() == [1, 2]


def test_same_seed_identical_different_seeds_differ_with_visits() -> None:
    m = learn([long_source(200)], **SETTINGS)
    a, b = generate_motion(m, 40.0, 99), generate_motion(m, 40.0, 99)
    for f in ("times", "postures", "cluster_ids", "visits"):
        assert getattr(a, f).tobytes() == getattr(b, f).tobytes()
    others = [generate_motion(m, 40.0, s) for s in (1, 2, 3)]
    assert len({tuple(g.visits.tolist()) for g in others + [a]}) == 4


def test_verbatim_limit_on_a_hand_made_cycle() -> None:
    # A strict cycle A B C A B C ...: without the limit the walk copies it for ever.
    m = learn([source("ABC" * 10 + "ACB" * 2)], **SETTINGS)
    free = generate_motion(m, 60.0, 0, max_verbatim=None)
    assert verbatim_run(free.visits, m.sequences) > 5
    g = generate_motion(m, 60.0, 0)
    assert verbatim_run(g.visits, m.sequences) <= 5 and g.times[-1] >= 60.0
    assert g.stats["verbatim_skips"] == 0


def test_verbatim_limit_dropped_where_the_graph_does_not_allow_it() -> None:
    # A B A B A B C A B C A B C A (the punch's graph at the present key frames): after A always B, so a
    # walk is made of "AB" and "ABC" blocks, and every way on copies 6 visits ("ABAB" + "C" is always
    # followed by A: A B A B C A is in the source; "AB AB AB" and "ABC ABC" are too). The search ends
    # quickly; then each corner copies one step past the limit, and the motion reaches its duration.
    m = learn([source("ABABABCABCABCA")], **SETTINGS)
    g = generate_motion(m, 60.0, 0)
    assert g.stats["verbatim_skips"] > 0 and g.times[-1] >= 60.0
    assert g.stats["backtracks"] <= 1000 and verbatim_run(g.visits, m.sequences) <= 7
    assert np.all(m.walk[g.visits[:-1], g.visits[1:]] > 0)


@pytest.fixture(scope="module")
def punch_keys(shared_demos):
    from mscript.demos import read_demo
    from mscript.keyframes.motion import KeyframeOptions, extract_keyframes
    from mscript.retarget import Cache, retarget
    from mscript.robots import load_robot

    robot = load_robot("g1")
    path = retarget(read_demo(shared_demos / "bandai1" / "dataset-1_punch_normal_001.bvh"), robot,
                    cache=Cache.default())
    return extract_keyframes(path, KeyframeOptions(interpolation="spline")), robot


def test_verbatim_and_range_on_a_real_clip(punch_keys) -> None:
    keys, robot = punch_keys
    # Vigilance 0.8: at the default 0.75 the present key frames (36) give a 3-cluster graph on which no
    # long walk keeps the verbatim limit (every way on copies 6 visits of the source); 0.8 gives 4.
    m = learn([keys], 0.8, lower=robot.lower, upper=robot.upper)
    assert 3 <= m.k <= 12 and np.trace(m.counts) == 0
    lo = np.maximum(np.asarray(keys.q).min(axis=0), robot.lower)
    hi = np.minimum(np.asarray(keys.q).max(axis=0), robot.upper)
    for seed in range(10):
        g = generate_motion(m, 60.0, seed)
        assert verbatim_run(g.visits, m.sequences) <= 5
        assert np.all(g.postures >= lo) and np.all(g.postures <= hi)
        assert np.all(g.visits[1:] != g.visits[:-1])


def test_vigilance_means_the_same_in_any_dimension() -> None:
    # The same 2-cluster data embedded in 2 and in 20 dimensions gives the same clusters.
    rng = np.random.default_rng(1)
    base = np.r_[np.zeros(20), np.ones(20)][:, None] + 0.05 * rng.standard_normal((40, 1))
    small = np.repeat(base, 2, axis=1) + 0.01 * rng.standard_normal((40, 2))
    big = np.repeat(base, 20, axis=1) + 0.01 * rng.standard_normal((40, 20))
    for vig in (0.5, 0.75):
        a, b = GaussianART(vig, 0.3, 0.3).fit(small), GaussianART(vig, 0.3, 0.3).fit(big)
        assert a.k == b.k == 2


@pytest.mark.parametrize("script", ["boxing", "dance"])
def test_stdlib_stochastic_scripts_run_end_to_end(script) -> None:
    import mscript
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "stdlib_motions" / f"{script}.motion"
    interp = mscript.Interpreter()
    traj = interp.run_file(path)
    assert interp.last_report is not None and interp.last_report.ok
    assert traj.duration >= (60.0 if script == "boxing" else 45.0)


def test_generated_key_postures_keep_a_collision_margin_on_talos() -> None:
    """boxing.motion's model on talos: every generated key posture keeps each pair's key margin (2 cm,
    or half the pair's calibrated reference distance), the moves between them and the spline the timing
    stage plays are checked too, and the clearance-checked generation is still bit-for-bit repeatable."""
    import mscript
    import mscript.models.stochastic as S
    from pathlib import Path
    from mscript.models.safety import KEY_MARGIN, Clearance
    from mscript.robots import load_robot

    captured = {}

    def capture(model, duration, seed, *args, **kw):
        captured.update(model=model, duration=duration)
        raise _Captured

    class _Captured(Exception):
        pass

    path = Path(__file__).resolve().parents[1] / "stdlib_motions" / "boxing.motion"
    original = S.generate_motion
    S.generate_motion = capture
    try:
        with pytest.raises(_Captured):
            mscript.Interpreter().run_file(path, robot="talos")
    finally:
        S.generate_motion = original
    robot = load_robot("talos")
    model = captured["model"]
    clearance = Clearance.for_model(robot, model)
    margin = clearance.margins["key"][:-1]  # the pairs' (the last column: balance)
    assert np.all(margin <= KEY_MARGIN) and np.median(margin) == KEY_MARGIN
    for seed in (0, 1):
        g = generate_motion(model, 20.0, seed, clearance=clearance, initial=robot.standing_q)
        assert g.stats["unsafe"] == 0
        inserted = g.stats["inserted"]
        visit_keys = np.ones(len(g.times), bool) if inserted == 0 else None
        for i, q in enumerate(g.postures):
            d = clearance.distances(q)
            if visit_keys is not None:
                assert np.all(d > margin), (seed, i, float(d.min()))
                assert clearance.com_margin(q) > clearance.margins["key"][-1]
            assert np.all(d > clearance.margins["path"][:-1])
        assert len(clearance.path_clear(g.times, g.postures)) == 0
        again = generate_motion(model, 20.0, seed, clearance=clearance, initial=robot.standing_q)
        assert again.postures.tobytes() == g.postures.tobytes() and again.times.tobytes() == g.times.tobytes()
        assert verbatim_run(g.visits, model.sequences) <= 5


# --- decks: variance-reduced transition draws -----------------------------


def test_quota_order_keeps_every_prefix_within_quota() -> None:
    from mscript.models.stochastic import quota_order

    rng = np.random.default_rng(4)
    for _ in range(30):
        w = rng.integers(0, 9, rng.integers(1, 7))
        if w.sum() == 0:
            continue
        order = quota_order(w)
        assert np.bincount(order, minlength=len(w)).tolist() == w.tolist()
        counts = np.cumsum(np.eye(len(w), dtype=int)[order], axis=0)         # (L, k): after n + 1 cards
        n = np.arange(1, len(order) + 1)[:, None]
        p = w / w.sum()
        assert np.all(counts >= np.floor(n * p - 1e-9)) and np.all(counts <= np.ceil(n * p + 1e-9))


def test_decks_are_the_walk_exactly() -> None:
    from mscript.models.stochastic import deck_weights

    m = learn([source("ABACABCBA"), source("CAB")], **SETTINGS)
    for c in range(m.k):
        w = np.bincount(m.decks[c], minlength=m.k)
        assert np.array_equal(w, deck_weights(m.walk[c]))
        np.testing.assert_allclose(w / w.sum(), m.walk[c], rtol=0, atol=1e-15)
    assert deck_weights(np.array([1 / 3, 2 / 3])).tolist() == [1, 2]
    # Not a small fraction: MAX_DECK cards by largest remainders.
    w = deck_weights(np.array([np.pi - 3, 4 - np.pi]))
    assert w.sum() == 4096 and abs(w[0] / 4096 - (np.pi - 3)) < 1 / 4096


def test_one_walk_tracks_every_row_within_two_cards() -> None:
    # Cut at random, a deck dealt in quota order keeps every window of n cards within 2 of n * p:
    # with nothing excluded (no verbatim limit), every row of one long walk does, at every prefix.
    m = learn([long_source(300)], **SETTINGS)
    for seed in (0, 1, 2):
        v = generate_motion(m, 600.0, seed, max_verbatim=None).visits
        assert np.all(m.walk[v[:-1], v[1:]] > 0)  # every transition follows a learned edge or jump
        for c in range(m.k):
            nxt = v[1:][v[:-1] == c]
            counts = np.cumsum(np.eye(m.k, dtype=int)[nxt], axis=0)
            n = np.arange(1, len(nxt) + 1)[:, None]
            assert len(nxt) > 50 and np.all(np.abs(counts - n * m.walk[c]) < 2), (seed, c)


def test_each_draw_alone_follows_the_learned_probabilities() -> None:
    # The first departure from the start cluster, over many seeds: distributed as its row (the random
    # cut makes every card of the deck equally likely to be first).
    m = learn([source("ABACABACAC")], **SETTINGS)
    assert m.walk[0].tolist() == [0.0, 0.4, 0.6]  # A -> B twice, A -> C three times
    firsts = np.array([generate_motion(m, 0.6, s, max_verbatim=None).visits[1] for s in range(600)])
    share = float(np.mean(firsts == 1))
    assert abs(share - 0.4) < 4 * np.sqrt(0.24 / 600)  # 4 standard deviations of i.i.d. draws
    # ... and different seeds do not all take the same way.
    assert 0 < share < 1


def test_decks_lower_the_per_motion_tv_distance() -> None:
    # Short motions see few transitions per row: their frequencies track the graph far better than
    # i.i.d. draws would (the expected TV distance of i.i.d. draws at these counts is ~0.2).
    m = learn([long_source(300)], **SETTINGS)
    tvs = []
    for seed in range(20):
        v = generate_motion(m, 8.0, seed, max_verbatim=None).visits
        counts = np.zeros((m.k, m.k))
        np.add.at(counts, (v[:-1], v[1:]), 1)
        rows = counts.sum(axis=1)
        ok = rows > 0
        tv = 0.5 * np.abs(counts[ok] / rows[ok, None] - m.walk[ok]).sum(axis=1)
        tvs.append(float((tv * rows[ok]).sum() / rows.sum()))
    assert np.mean(tvs) < 0.1


# --- batched kinematics, pair levers, balance -----------------------------


@pytest.mark.parametrize("name", ["g1", "romeo"])
def test_batched_kinematics_matches_pinocchio(name) -> None:
    import pinocchio as pin

    from mscript.models.safety import Kinematics
    from mscript.robots import load_robot
    from mscript.validate.geometry import collision_model

    robot = load_robot(name)
    model, data, cm = robot.model, robot.model.createData(), collision_model(robot)
    gj = np.array([g.parentJoint for g in cm.hull.geometryObjects])
    rng = np.random.default_rng(0)
    moving = rng.random(model.nq) < 0.5
    kin = Kinematics(model, gj, np.asarray(cm.sphere_centres), moving)
    base = np.asarray(robot.standing_q, float)
    Q = np.tile(base, (6, 1))
    Q[:, moving] += rng.uniform(-0.6, 0.6, (6, int(moving.sum())))
    for batch in (Q, np.vstack([Q, base + 0.2])):  # the second: the fixed joints differ too
        centres, com = kin(batch)
        for i, q in enumerate(batch):
            pin.forwardKinematics(model, data, q)
            H = np.array([m.homogeneous for m in data.oMi])[gj]
            want = np.einsum("gij,gj->gi", H[:, :3, :3], np.asarray(cm.sphere_centres)) + H[:, :3, 3]
            np.testing.assert_allclose(centres[i], want, atol=1e-12)
            np.testing.assert_allclose(com[i], pin.centerOfMass(model, data, q, False), atol=1e-12)


def test_pair_levers_bound_how_far_a_move_brings_two_bodies() -> None:
    from mscript.models.safety import Clearance
    from mscript.robots import load_robot

    robot = load_robot("g1")
    cl = Clearance(robot)
    rng = np.random.default_rng(2)
    cols = np.arange(cl.n_pairs)
    lo, hi = cl.q_min, cl.q_max
    for _ in range(6):
        q0 = np.clip(np.asarray(robot.standing_q) + rng.uniform(-0.5, 0.5, robot.n_joints), lo, hi)
        q1 = np.clip(q0 + rng.uniform(-0.15, 0.15, robot.n_joints), lo, hi)
        d0, d1 = cl._exact(q0, cols), cl._exact(q1, cols)
        bound = cl.levers[:-1] @ np.abs(q1 - q0)
        assert np.all(np.abs(d1 - d0) <= bound + 1e-6)
        # The tighter per-pair lever never exceeds the validator's per-joint one.
        assert np.all(cl.levers[:-1] <= cl.cm.pair_joints[cl.pairs] * np.asarray(cl.cm.lever)[None, :] + 1e-12)
        c0, c1 = cl.com_margin(q0), cl.com_margin(q1)
        assert abs(c1 - c0) <= cl.levers[-1] @ np.abs(q1 - q0) + 1e-9


def _shape_points(cl):
    """Per hull shape of ``cl``'s collision model, its points in its parent joint's frame ``(n, 3)``."""
    from mscript.validate.geometry import geometry_points

    out = []
    for obj in cl.cm.hull.geometryObjects:
        R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
        out.append(geometry_points(obj.geometry) @ R.T + t)
    return out


def _placements(cl, q):
    """``(R (G, 3, 3), t (G, 3))``: the world placement of every shape's parent joint at ``q``."""
    import pinocchio as pin

    pin.forwardKinematics(cl.model, cl.data, q)
    R = np.array([np.asarray(m.rotation) for m in cl.data.oMi])[cl.gjoint]
    t = np.array([np.asarray(m.translation) for m in cl.data.oMi])[cl.gjoint]
    return R, t


@pytest.mark.parametrize("name", ["g1", "talos", "icub"])
def test_exact_reach_levers_bound_each_joints_motion(name) -> None:
    """The per-pair levers (the shapes' exact reach from their joints' origins and axes, the child joint's
    distance from its parent's axis): turning one joint alone by up to 0.4 rad, densely sampled, moves no
    point of any shape of a pair on its path by more than that pair's lever times the angle (the other
    shape does not move); and the levers are tighter than the bounding spheres' somewhere."""
    from mscript.models import safety
    from mscript.robots import load_robot

    robot = load_robot(name)
    cl = safety.Clearance(robot)
    pts = _shape_points(cl)
    rng = np.random.default_rng(5)
    lo, hi = cl.q_min, cl.q_max
    used = np.flatnonzero((cl.lever_pairs > 0).any(axis=0))
    worst = 0.0
    for _ in range(2):
        q0 = np.clip(np.asarray(robot.standing_q) + rng.uniform(-0.8, 0.8, robot.n_joints), lo, hi)
        R0, t0 = _placements(cl, q0)
        x0 = [p @ R0[g].T + t0[g] for g, p in enumerate(pts)]
        for j in used:
            step = 0.4 * rng.choice([-1.0, 1.0])
            for u in np.linspace(0.05, 1.0, 20):
                q = q0.copy()
                q[j] += u * step
                R, t = _placements(cl, q)
                moved = np.array([np.linalg.norm(p @ R[g].T + t[g] - x0[g], axis=1).max() for g, p in enumerate(pts)])
                rows = np.flatnonzero(cl.cm.pair_joints[cl.pairs, j])
                got = np.maximum(moved[cl.ga[rows]], moved[cl.gb[rows]])
                bound = cl.lever_pairs[rows, j] * abs(u * step)
                assert np.all(got <= bound + 1e-9), (robot.joint_names[j], float(np.max(got - bound)))
                worst = max(worst, float(np.max(got / np.maximum(bound, 1e-12))))
    assert worst > 0.5  # the bound is not vacuous
    old = safety.EXACT_REACH
    try:
        safety.EXACT_REACH = False
        sphere = safety.Clearance(robot)
    finally:
        safety.EXACT_REACH = old
    assert np.all(cl.lever_pairs <= sphere.lever_pairs + 1e-12)
    assert np.mean(cl.lever_pairs[cl.lever_pairs > 0] / sphere.lever_pairs[cl.lever_pairs > 0]) < 0.97


def test_generated_dance_keeps_balance_and_validates(shared_demos) -> None:
    """The Bandai dance on g1: every generated key posture keeps the balance key margin (the
    validator's criterion: centre of mass inside the standing feet's support polygon), and the timed
    motion passes validation (limits, self-collision, balance)."""
    from mscript.compose import Piece
    from mscript.compose.timed import time_pieces
    from mscript.demos import read_demo
    from mscript.keyframes.motion import KeyframeOptions, extract_keyframes
    from mscript.models.safety import Clearance
    from mscript.retarget import Cache, retarget
    from mscript.robots import load_robot
    from mscript.validate import validate

    robot = load_robot("g1")
    path = retarget(read_demo(shared_demos / "bandai1" / "dataset-1_dance-short_normal_001.bvh"), robot,
                    cache=Cache.default())
    m = learn([extract_keyframes(path, KeyframeOptions(interpolation="spline"))], lower=robot.lower,
              upper=robot.upper)
    cl = Clearance.for_model(robot, m)
    assert 0 < cl.margins["key"][-1] <= 0.01
    g = generate_motion(m, 20.0, 3, clearance=cl, initial=robot.standing_q)
    assert g.stats["unsafe"] == 0
    n_visit_keys = len(g.times) - g.stats["inserted"]
    margins = np.array([cl.com_margin(q) for q in g.postures])
    assert np.sum(margins > cl.margins["key"][-1]) >= n_visit_keys and np.all(margins > cl.margins["path"][-1])
    traj, _ = time_pieces([Piece(np.asarray(g.times, float), np.array(g.postures, float), m.active, "stochastic",
                                 keyframes=True)], robot)
    report = validate(traj, robot)
    assert report.ok, [(v.kind, v.subject, v.time) for v in report.violations][:5]


def test_fail_fast_checks_give_the_full_checks_verdict() -> None:
    """check_visit stops at the first posture or move found not clear: its verdict must be the full
    check's (every key posture above the margin, every move clear), on visits that pass and on visits
    that fail; the batched hull distances are the one-posture ones (to GJK's tolerance: coal warm-starts
    each pair from its last query, so a value depends on the pair's history by ~1e-6 m)."""
    from mscript.models.safety import Clearance, _Table
    from mscript.robots import load_robot

    robot = load_robot("g1")
    arms = np.array(["shoulder" in n or "elbow" in n or "wrist" in n for n in robot.joint_names])
    cl = Clearance(robot, arms)
    rng = np.random.default_rng(5)
    base = np.asarray(robot.standing_q, float)
    verdicts = []
    for i in range(16):
        q = np.tile(base, (3, 1))
        q[:, arms] += rng.uniform(-0.4, 0.4, int(arms.sum())) + rng.uniform(-1, 1, (3, int(arms.sum()))) * 0.05 * (i % 4)
        q = np.clip(q, cl.q_min, cl.q_max)
        full, fast = _Table(cl, q), _Table(cl, q)
        keys = np.arange(3)
        ok = cl._above(full, keys, "key").all()
        assert cl._above(fast, keys, "key", fail_fast=True).all() == ok
        if ok:
            a, b = np.array([0, 1]), np.array([1, 2])
            ok = cl.check_chords(full, a, b)[0].all()
            assert cl.check_chords(fast, a, b, fail_fast=True)[0].all() == ok
        verdicts.append(bool(ok))
        assert (cl.check_visit(q, None) is not None) == ok
    assert any(verdicts) and not all(verdicts), verdicts
    Q = np.clip(base + rng.uniform(-0.5, 0.5, (4, robot.n_joints)), cl.q_min, cl.q_max)
    rows, cols = np.repeat(np.arange(4), 5), rng.integers(0, cl.n_pairs, 20)
    got = cl._hull_distances(Q, rows, cols)
    want = np.concatenate([cl._exact(Q[r], cols[rows == r]) for r in range(4)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    assert np.ptp(got) > 0.01


def test_slab_bounds_never_exceed_the_hull_distance() -> None:
    """The slab bound (a shape's sphere against the other's 26-DOP) is a lower bound of the hull (and so
    mesh) distance in every posture: random postures over a third of the joint ranges on g1 and talos,
    every pair the spheres put closer than EXACT_BELOW measured on hulls. It must also do something: lift
    many sphere bounds, some by centimetres."""
    from mscript.models.safety import EXACT_BELOW, Clearance
    from mscript.robots import load_robot

    for name in ("g1", "talos"):
        robot = load_robot(name)
        cl = Clearance(robot)
        assert cl.slabs
        rng = np.random.default_rng(7)
        span = (robot.upper - robot.lower) * 0.3
        Q = np.clip(robot.standing_q + rng.uniform(-1, 1, (60, robot.n_joints)) * span, cl.q_min, cl.q_max)
        V, _ = cl._bounds(Q)
        centres, _ = cl.kin.columns(Q)
        diff = centres[cl.ga] - centres[cl.gb]
        spheres = (np.sqrt((diff ** 2).sum(axis=1)) - cl.rsum[:, None]).T
        P = cl.n_pairs
        assert np.all(V[:, :P] >= spheres)
        lifted = 0
        for i in range(len(Q)):
            cols = np.flatnonzero(spheres[i] < EXACT_BELOW)
            hull = cl._exact(Q[i], cols)
            assert np.all(V[i, cols] <= hull + 1e-12), (name, i, float(np.max(V[i, cols] - hull)))
            lifted += int(np.sum(V[i, cols] > spheres[i, cols] + 0.01))
        assert lifted > 50, (name, lifted)


def test_spline_deviation_bounds_the_played_curve() -> None:
    """spline_deviation bounds how far the played curve (the timing stage's QuinticPath through the
    clipped key postures, kept inside g1's limits: knots near them flattened) leaves each interval's
    chord, per joint: never below the largest of 2000 samples per interval, and tight (the Bernstein
    hull on 8 pieces: within 5%)."""
    from mscript.models.safety import spline_deviation
    from mscript.robots import load_robot
    from mscript.timing import Limits
    from mscript.timing.pathtime import QuinticPath

    robot = load_robot("g1")
    lim = Limits.from_robot(robot)
    lo, hi = np.asarray(lim.q_min), np.asarray(lim.q_max)
    rng = np.random.default_rng(11)
    n_keys = 40
    times = np.cumsum(np.r_[0.0, rng.uniform(0.1, 2.0, n_keys - 1)]) + 3.0
    mid, span = 0.5 * (lo + hi), hi - lo
    q = np.clip(mid + rng.uniform(-0.6, 0.6, (n_keys, robot.n_joints)) * span, lo, hi)
    path = QuinticPath(times - times[0], q, lo, hi)
    assert path.flattened.any()  # the limits shape the curve: the bound must hold for the curve played
    h = np.diff(times)
    dev = spline_deviation(path, times[:-1] - times[0], h, q[:-1], q[1:])
    u = np.linspace(0.0, 1.0, 2001)
    s = (times[:-1, None] - times[0] + h[:, None] * u[None, :]).ravel()
    got = np.asarray(path(s, 0)).reshape(len(h), len(u), -1)
    chord = q[:-1, None, :] + u[None, :, None] * (q[1:] - q[:-1])[:, None, :]
    sampled = np.abs(got - chord).max(axis=1)
    assert np.all(sampled <= dev)
    assert np.all(dev <= 1.05 * sampled + 1e-6), float(np.max(dev - sampled))
    assert sampled.max() > 0.1  # the curve does leave its chords


def test_certified_spline_intervals_keep_the_path_margins() -> None:
    """The path check's certificate (no forward kinematics: the chord bound ``(v_i + v_i+1 - travel) / 2``
    from the key postures' values, minus ``lever . dev`` for the spline's exact deviation from the chord)
    is sound: on small random moves of g1's arms, some intervals are certified, and each keeps every
    column (hull distances, the balance margin) above the path margins at 200 points of the played
    curve; the travel bound alone is a lower bound of every column at 65 points of each chord."""
    from mscript.models.safety import Clearance, KeyCheck, _Table, spline_deviation
    from mscript.robots import load_robot
    from mscript.timing.pathtime import QuinticPath

    robot = load_robot("g1")
    arms = np.array(["shoulder" in n or "elbow" in n or "wrist" in n for n in robot.joint_names])
    cl = Clearance(robot, arms)
    rng = np.random.default_rng(3)
    base = np.asarray(robot.standing_q, float)
    k = 6
    keys_q = np.tile(base, (k + 1, 1))
    keys_q[:, arms] += np.cumsum(rng.uniform(-0.05, 0.05, (k + 1, int(arms.sum()))), axis=0)
    keys_q = np.clip(keys_q, cl.q_min, cl.q_max)
    times = np.arange(k + 1) * 1.5
    tv = _Table(cl, keys_q)
    tv.refine(np.arange(k + 1), tv.V < 0.1)
    v = tv.V[:k + 1].copy()
    cert = 0.5 * (v[:-1] + v[1:] - np.abs(np.diff(keys_q, axis=0)) @ cl.levers.T)            # (k, C)
    for i in range(k):
        for x in np.linspace(0.0, 1.0, 65):
            qx = keys_q[i] + x * (keys_q[i + 1] - keys_q[i])
            vx = cl.values(qx)
            near = np.flatnonzero(vx[:-1] < 0.1)
            vx[near] = cl._exact(qx, near)
            assert np.all(vx >= cert[i] - 1e-6), (i, x, float(np.min(vx - cert[i])))
    kc = KeyCheck(values=v, exact=tv.E[:k + 1].copy(), proven=np.zeros(k + 1, bool))
    assert len(cl.path_clear(times, keys_q, kc)) == 0
    path = QuinticPath(times, keys_q, cl.q_min, cl.q_max)
    dev = spline_deviation(path, times[:-1], np.diff(times), keys_q[:-1], keys_q[1:])
    done = (cert - dev @ cl.levers.T > cl.margins["path"][None, :]).all(axis=1)
    assert done.any()
    for i in np.flatnonzero(done):
        for x in np.linspace(0.0, 1.0, 200):
            vx = cl.values(np.asarray(path(np.array([times[i] + 1.5 * x]), 0))[0])
            assert np.all(vx > cl.margins["path"]), (i, x)


def test_per_posture_columns_give_the_same_values() -> None:
    """A bisection's new postures are measured for their own open columns only (``cols`` per posture, or
    per posture of a column subset): the entries asked for are the ones a batch-wide column set gives,
    bit for bit (the motions stay the same), and the others are -inf (never taken as clear)."""
    from mscript.models.safety import Clearance
    from mscript.robots import load_robot

    robot = load_robot("g1")
    cl = Clearance(robot)
    rng = np.random.default_rng(2)
    span = (robot.upper - robot.lower) * 0.2
    Q = np.clip(robot.standing_q + rng.uniform(-1, 1, (40, robot.n_joints)) * span, cl.q_min, cl.q_max)
    per = rng.random((40, cl.n_columns)) < 0.1
    per[:20, -1] = False
    union, _ = cl._bounds(Q, per.any(axis=0))
    rows, _ = cl._bounds(Q, per)
    cidx = np.flatnonzero(per.any(axis=0))
    sub, _ = cl._bounds(Q, (per[:, cidx], cidx))
    for got in (rows, sub):
        assert np.array_equal(got[per], union[per])
        assert np.all(np.isneginf(got[:, :-1][~per[:, :-1]]))
    assert np.all(np.isfinite(union[per])) and per.sum() > 500


def test_a_cluster_no_repair_makes_clear_is_excluded_and_the_walk_goes_on(shared_demos) -> None:
    """The walk is drawn unchecked, then checked at once: where no redraw (nor a demonstrated run) makes a
    visit clear, its cluster is excluded at that step and the walk goes on from the visit before it
    (cut back, drawn again, checked again). A clearance that rejects every posture nearest one cluster's
    mean forces that path: no key posture of the motion is one of those, it still reaches its duration, its spline
    keeps the path margins on a full check, and the same seed gives the same motion."""
    from mscript.demos import read_demo
    from mscript.keyframes.motion import KeyframeOptions, extract_keyframes
    from mscript.models.safety import Clearance
    from mscript.retarget import Cache, retarget
    from mscript.robots import load_robot

    robot = load_robot("g1")
    path = retarget(read_demo(shared_demos / "bandai1" / "dataset-1_dance-short_normal_001.bvh"), robot,
                    cache=Cache.default())
    m = learn([extract_keyframes(path, KeyframeOptions(interpolation="spline"))], lower=robot.lower,
              upper=robot.upper)
    means = np.asarray(m.means, float)
    act = np.asarray(m.active, bool)
    standing = int(np.argmin(((np.asarray(robot.standing_q)[act] - means[:, act]) ** 2).sum(axis=1)))
    real = Clearance.for_model(robot, m)

    def picky_for(forbidden: int) -> Clearance:
        class Picky(Clearance):
            def _above(self, t, rows, level, mask=None, fail_fast=False, cidx=None):
                out = super()._above(t, rows, level, mask, fail_fast, cidx)
                q = t.Q[rows][:, act]
                near = np.argmin(((q[:, None, :] - means[None][..., act]) ** 2).sum(axis=2), axis=1)
                return out & (near != forbidden)
        return Picky.for_model(robot, m)

    # The most populated cluster (not the one nearest standing, where the motion starts) whose region,
    # rejected, makes some repair fail.
    for forbidden in (int(c) for c in np.argsort(m.populations)[::-1] if c != standing):
        picky = picky_for(forbidden)
        runs = [generate_motion(m, 20.0, seed, clearance=picky, initial=robot.standing_q) for seed in (0, 1, 2)]
        if sum(g.stats["bans"] for g in runs) > 0:
            break
    else:
        raise AssertionError("no cluster's exclusion was needed")
    for g in runs:
        q = np.asarray(g.postures)[:, act]
        near = np.argmin(((q[:, None, :] - means[None][..., act]) ** 2).sum(axis=2), axis=1)
        assert not np.any(near == forbidden)
        assert g.stats["unsafe"] == 0 and g.times[-1] >= 20.0
        assert len(real.path_clear(g.times, g.postures)) == 0
    again = generate_motion(m, 20.0, 1, clearance=picky, initial=robot.standing_q)
    assert again.postures.tobytes() == runs[1].postures.tobytes() and again.times.tobytes() == runs[1].times.tobytes()
