"""Metrics against independent computations and their invariances."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.paper.metrics import discrete_frechet, per_axis_deviation, procrustes_rmse

coords = st.floats(-100, 100, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def paths(max_len=25):
    return arrays(np.float64, st.tuples(st.integers(1, max_len), st.just(2)), elements=coords)


def frechet_by_recursion(p, q):
    """Eiter and Mannila's definition, memoised recursion, no numpy."""

    @functools.cache
    def c(i, j):
        d = math.dist(p[i], q[j])
        if i == 0 and j == 0:
            return d
        if i == 0:
            return max(c(0, j - 1), d)
        if j == 0:
            return max(c(i - 1, 0), d)
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d)

    return c(len(p) - 1, len(q) - 1)


@given(paths(), paths())
def test_frechet_matches_the_recursive_definition(p, q):
    expected = frechet_by_recursion([tuple(x) for x in p], [tuple(x) for x in q])
    assert discrete_frechet(p, q) == pytest.approx(expected, rel=1e-12, abs=1e-12)


@given(paths(), paths())
def test_frechet_is_symmetric_and_bounded_below_by_the_ends(p, q):
    d = discrete_frechet(p, q)
    assert d == pytest.approx(discrete_frechet(q, p))
    assert d >= max(math.dist(p[0], q[0]), math.dist(p[-1], q[-1])) - 1e-9


@given(
    arrays(np.float64, st.tuples(st.integers(3, 30), st.just(2)), elements=coords),
    st.floats(0, 2 * math.pi),
    coords,
    coords,
)
def test_procrustes_ignores_rotation_and_translation(p, angle, dx, dy):
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    assert procrustes_rmse(p, p @ rot.T + [dx, dy]) == pytest.approx(0.0, abs=1e-6 * (1 + np.abs(p).max()))


def test_procrustes_measures_what_alignment_cannot_remove():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    # a 2× larger copy: best alignment leaves offsets of −1, 0, +1 along the line
    assert procrustes_rmse(p, 2 * p) == pytest.approx(math.sqrt(2 / 3))


def test_procrustes_does_not_reflect():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    mirrored = p * [1.0, -1.0]
    assert procrustes_rmse(p, mirrored) > 0.3


def test_per_axis_deviation_by_hand():
    truth = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0]])
    est = np.array([[0.0, 0.0], [2.0, 1.0], [2.0, 2.0]])
    # normalised: truth x (0, .5, 1), y (0, .5, 1); est x (0, 1, 1), y (0, .5, 1)
    assert per_axis_deviation(truth, est).tolist() == pytest.approx([math.sqrt(0.25 / 3), 0.0])


grid = st.integers(-10_000, 10_000).map(lambda v: v / 100)  # no ranges lost under the shift


@given(
    arrays(np.float64, st.tuples(st.integers(1, 25), st.just(2)), elements=grid),
    st.floats(0.1, 10),
    st.floats(0.1, 10),
    grid,
)
def test_per_axis_deviation_ignores_per_axis_scale_and_start(p, sx, sy, shift):
    assert np.allclose(per_axis_deviation(p, p * [sx, sy] + shift), 0.0, atol=1e-9)


def test_shapes_must_match():
    with pytest.raises(ValueError, match="matching"):
        per_axis_deviation(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-empty"):
        discrete_frechet(np.zeros((0, 2)), np.zeros((4, 2)))


def test_a_handover_in_a_turn_costs_the_heading_step_times_the_distance():
    """The formation held still and exact around the old leader; the new one stands in its slot but
    heads 10° more to the left, as a robot on an outer arc does: its transient is all heading step."""
    from swarm.run.metrics import leadership_metrics

    slots = np.array([[0.0, 0.0], [-1.5, 1.0], [-1.5, -1.0], [-3.0, 0.0]])  # a wedge, robot 0 ahead
    t = np.arange(0.0, 4.0, 0.1)
    poses = np.zeros((len(t), 4, 3))
    poses[..., :2] = slots + np.array([10.0, 5.0])  # at rest, heading 0: exactly in formation around robot 0
    leaders = np.where(t < 2.0, 0, 1)
    poses[t >= 2.0, 1, 2] = math.radians(10.0)  # the new leader's heading
    alive = np.ones((len(t), 4), dtype=bool)
    handover = {"t": 2.0, "term": 2, "robot": 1, "from": 0, "reason": "schedule"}
    every = np.broadcast_to(slots, poses[..., :2].shape)
    report = leadership_metrics(t, poses, leaders, every, alive, [handover], 10.0, 0.1, 0.1, 0.5)
    h = report["handovers"][0]
    assert h["heading_step_deg"] == pytest.approx(10.0)
    # by hand: each of robots 0, 2, 3 is off by the chord 2·sin(5°)·d, d its distance from robot 1's slot
    chords = [2 * math.sin(math.radians(5.0)) * math.dist(slots[1], slots[i]) for i in (0, 2, 3)]
    assert h["heading_share_m"] == pytest.approx(np.mean(chords))
    assert h["transient_m"] == pytest.approx(h["heading_share_m"])  # nothing else moved


def test_the_heading_step_is_taken_between_the_two_leaders_whatever_the_sample_at_the_handover():
    """In a run the handover's time is a sample's own, and the trace still has the old leader at
    it: the step is from the old leader's last sample to the new one's first, never from the old
    leader to itself (which read as no step at all)."""
    from swarm.run.metrics import leadership_metrics

    slots = np.array([[0.0, 0.0], [-1.5, 1.0], [-1.5, -1.0]])
    t = np.round(np.arange(0.0, 4.0, 0.1), 10)
    poses = np.zeros((len(t), 3, 3))
    poses[..., :2] = slots + np.array([10.0, 5.0])
    poses[:, 1, 2] = math.radians(4.0)  # robot 1 heads 4° left of robot 0 throughout
    leaders = np.where(t <= 2.0, 0, 1)  # the sample at 2.0 is still robot 0's
    alive = np.ones((len(t), 3), dtype=bool)
    handover = {"t": 2.0, "term": 2, "robot": 1, "from": 0, "reason": "schedule"}
    every = np.broadcast_to(slots, poses[..., :2].shape)
    report = leadership_metrics(t, poses, leaders, every, alive, [handover], 10.0, 0.1, 0.1, 0.5)
    assert report["handovers"][0]["heading_step_deg"] == pytest.approx(4.0)
