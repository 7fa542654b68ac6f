"""The range-and-bearing sensor's compiled line of sight against the numpy code it replaced, bit for bit.

The reference below is that code as it was (commit 323b152): every pair ``i < j`` within range,
each tested against every disc, then the obstacles. The kernel
(:func:`swarm.sim.sight_kernels.open_pairs`) sorts the robots into a grid and tests a segment only
against the discs of the cells it reaches; it must give the same pairs in the same order, and
:func:`swarm.sim.range_bearing.sense` the same readings from the same draws.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.sim.range_bearing import Obstacles, RangeBearingConfig, RangeBearingReadings, read_pairs, sense
from swarm.sim.sight_kernels import both_ways, open_pairs

NO_CIRCLES = np.zeros((0, 3))


def reference_discs_block(start, end, centre, radius, skip=None):
    """Whether each segment passes strictly inside any disc (except the two in ``skip``): all of them."""
    x0, y0 = start[:, 0:1], start[:, 1:2]
    dx, dy = end[:, 0:1] - x0, end[:, 1:2] - y0
    length2 = dx * dx + dy * dy
    wx, wy = centre[:, 0] - x0, centre[:, 1] - y0
    t = (wx * dx + wy * dy) / np.where(length2 > 0, length2, 1.0)
    t = np.minimum(np.maximum(t, 0.0), 1.0)
    ox, oy = wx - t * dx, wy - t * dy
    inside = ox * ox + oy * oy < radius * radius
    if skip is not None:
        rows = np.arange(len(x0))
        inside[rows, skip[0]] = False
        inside[rows, skip[1]] = False
    return inside.any(axis=1)


def reference_pairs(xy, radii, obstacles, max_range, robots_occlude):
    """The pairs ``i < j`` that see each other, as the numpy code found them."""
    n = len(xy)
    i, j = np.triu_indices(n, 1)
    gap = xy[j] - xy[i]
    near = np.hypot(gap[:, 0], gap[:, 1]) <= max_range
    i, j = i[near], j[near]
    blocked = np.zeros(i.size, dtype=bool)
    if robots_occlude and n > 2:
        blocked |= reference_discs_block(xy[i], xy[j], xy, radii, skip=(i, j))
    if obstacles is not None and len(obstacles):
        open_ = ~blocked
        hit = np.zeros(open_.sum(), dtype=bool)
        if len(obstacles.circles):
            circles = obstacles.circles
            hit |= reference_discs_block(xy[i[open_]], xy[j[open_]], circles[:, :2], circles[:, 2])
        if obstacles.polygons:
            hit |= obstacles.polygons_block(xy[i[open_]], xy[j[open_]])
        blocked[open_] = hit
    return i[~blocked], j[~blocked]


def reference_sense(config, poses, radii, rng, obstacles=None):
    """:func:`sense` as it was: the ordered pairs from :func:`reference_pairs` and a full ``(n, n)``
    matrix (what the kernels replaced), then read as :func:`sense` reads them."""
    xy = poses[:, :2]
    i, j = reference_pairs(
        xy, radii, obstacles if config.obstacles_occlude else None, config.max_range, config.robots_occlude
    )
    seen = np.zeros((len(xy), len(xy)), dtype=bool)
    seen[i, j] = seen[j, i] = True
    observer, target = np.nonzero(seen)
    return read_pairs(config, poses, observer.astype(np.int64), target.astype(np.int64), rng)


def assert_same_readings(a, b):
    for field in RangeBearingReadings.__dataclass_fields__:
        x, y = getattr(a, field), getattr(b, field)
        assert x.dtype == y.dtype and np.array_equal(x, y), field


def assert_same_pairs(xy, radii, obstacles, max_range, robots_occlude):
    circles = obstacles.circles if obstacles is not None else NO_CIRCLES
    i, j = open_pairs(xy, radii, max_range, robots_occlude, circles)
    if obstacles is not None and obstacles.polygons and i.size:
        open_ = ~obstacles.polygons_block(xy[i], xy[j])
        i, j = i[open_], j[open_]
    ri, rj = reference_pairs(xy, radii, obstacles, max_range, robots_occlude)
    assert i.tolist() == ri.tolist() and j.tolist() == rj.tolist()


@st.composite
def scenes(draw):
    """Robots scattered, clustered or on a line (degenerate cells), radii from 0, some circles and
    a triangle; coordinates rounded to a coarse grid in some scenes, so discs graze segments exactly."""
    n = draw(st.integers(0, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    gen = np.random.default_rng(seed)
    layout = draw(st.sampled_from(["scatter", "cluster", "line", "lattice"]))
    span = draw(st.sampled_from([1.0, 8.0, 40.0]))
    if layout == "scatter":
        xy = gen.uniform(-span, span, (n, 2))
    elif layout == "cluster":
        xy = gen.normal(0.0, 0.2 * span, (n, 2)) + gen.integers(0, 3, (n, 1)) * span
    elif layout == "line":
        xy = np.c_[gen.uniform(0, span, n), np.full(n, 1.5)]
    else:
        side = max(1, math.ceil(math.sqrt(n)))
        xy = np.c_[np.arange(n) % side, np.arange(n) // side] * (span / side) + gen.normal(0, 0.02, (n, 2))
    if draw(st.booleans()):
        xy = np.round(xy * 4) / 4  # coincident robots, segments exactly tangent to discs
    radii = gen.choice([0.0, 0.1, 0.2, 0.5, 1.5], n) if draw(st.booleans()) else np.full(n, 0.2)
    m = draw(st.integers(0, 3))
    circles = np.c_[gen.uniform(-span, span, (m, 2)), gen.uniform(0.1, 0.3 * span + 0.1, m)]
    polygons = []
    if draw(st.booleans()):
        centre, angles = gen.uniform(-span, span, 2), np.sort(gen.uniform(0, 2 * np.pi, 3))
        polygons = [centre + np.c_[np.cos(angles), np.sin(angles)] * gen.uniform(0.2, 0.3 * span + 0.2)]
    obstacles = Obstacles(circles, polygons) if len(circles) or polygons else None
    max_range = draw(st.sampled_from([math.inf, 0.5, 0.3 * span, 2.0 * span, 1e300]))
    return xy, radii, obstacles, max_range


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.booleans())
def test_open_pairs_are_the_references_pair_for_pair(scene, robots_occlude):
    xy, radii, obstacles, max_range = scene
    assert_same_pairs(xy, radii, obstacles, max_range, robots_occlude)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.sampled_from(["typical", "perfect", "epuck"]), st.booleans(), st.booleans())
def test_sense_is_the_references_reading_for_reading(scene, preset, robots_occlude, obstacles_occlude):
    xy, radii, obstacles, _ = scene
    poses = np.c_[xy, np.linspace(-3.0, 3.0, len(xy))]
    config = RangeBearingConfig.preset(
        preset, robots_occlude=robots_occlude, obstacles_occlude=obstacles_occlude
    )
    a = sense(config, poses, radii, np.random.default_rng(7), obstacles)
    b = reference_sense(config, poses, radii, np.random.default_rng(7), obstacles)
    assert_same_readings(a, b)


@pytest.mark.parametrize("max_range", [20.0, math.inf])
def test_a_jittered_formation_of_120_gives_the_references_pairs(max_range):
    """A grown scenario's grid at its spacing (1.5 m, radius 0.2 m): most pairs hidden by a
    neighbour, a few seen along the lattice's rational directions; and one obstacle."""
    gen = np.random.default_rng(3)
    xy = np.c_[np.arange(120) % 11, np.arange(120) // 11] * 1.5 + gen.normal(0, 0.05, (120, 2))
    radii = np.full(120, 0.2)
    assert_same_pairs(xy, radii, Obstacles([[7.5, 6.0, 1.0]]), max_range, True)
    poses = np.c_[xy, gen.uniform(-3, 3, 120)]
    config = RangeBearingConfig.typical(max_range=max_range)
    a = sense(config, poses, radii, np.random.default_rng(1), Obstacles([[7.5, 6.0, 1.0]]))
    assert_same_readings(
        a, reference_sense(config, poses, radii, np.random.default_rng(1), Obstacles([[7.5, 6.0, 1.0]]))
    )


def test_both_ways_orders_readings_as_nonzero_of_the_symmetric_matrix():
    gen = np.random.default_rng(5)
    n = 30
    seen = np.triu(gen.random((n, n)) < 0.3, 1)
    i, j = np.nonzero(seen)
    observer, target = both_ways(n, i.astype(np.int64), j.astype(np.int64))
    expect = np.nonzero(seen | seen.T)
    assert observer.tolist() == expect[0].tolist() and target.tolist() == expect[1].tolist()


def test_no_robots_one_robot_and_coincident_robots():
    for n in (0, 1):
        i, j = open_pairs(np.zeros((n, 2)), np.full(n, 0.2), math.inf, True, NO_CIRCLES)
        assert i.size == j.size == 0
    assert_same_pairs(np.zeros((5, 2)), np.full(5, 0.2), None, math.inf, True)
    assert_same_pairs(np.zeros((5, 2)), np.zeros(5), None, 1.0, True)


@pytest.mark.parametrize("scale", [1e150, 1e155, 1e200])
def test_robots_so_far_apart_that_the_arithmetic_overflows_give_the_references_pairs(scale):
    """Past some 1e154 m the squares overflow (the grid's area, the segments' lengths): the kernel
    then tests every disc in one cell, and its clipping keeps a NaN as numpy's does."""
    gen = np.random.default_rng(int(math.log10(scale)))
    xy = gen.uniform(-1, 1, (30, 2)) * scale
    xy[:10] = gen.uniform(-1, 1, (10, 2))  # and some near the origin, at ordinary distances
    radii = gen.choice([0.0, 0.2, 0.5], 30)
    with np.errstate(all="ignore"):
        for max_range in (math.inf, 1.0, 1e300):
            assert_same_pairs(xy, radii, Obstacles([[0.0, 0.0, 0.3]]), max_range, True)
