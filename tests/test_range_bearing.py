"""The range-and-bearing sensor: hand-computed readings, occlusion, range, loss, noise, seeds."""

import math

import numpy as np
import pytest

from swarm.sim.range_bearing import (
    PRESETS,
    Obstacles,
    RangeBearingConfig,
    line_of_sight,
    sense,
)
from swarm.sim.world import CircleObstacle, PolygonObstacle

PERFECT = RangeBearingConfig.perfect()


def rng(seed=0):
    return np.random.default_rng(seed)


def pairs(readings):
    return list(zip(readings.observer.tolist(), readings.target.tolist(), strict=True))


def test_presets_and_their_numbers():
    assert PRESETS == ("perfect", "typical", "epuck")
    typical = RangeBearingConfig.preset("typical")
    assert typical == RangeBearingConfig()
    assert typical.range_sigma == 0.10  # the DWM1000's ±10 cm, read as one σ
    epuck = RangeBearingConfig.preset("epuck")
    assert epuck.max_range == 0.80 and epuck.drop_probability == 0.85
    assert PERFECT.max_range == math.inf and PERFECT.drop_probability == 0.0
    with pytest.raises(ValueError, match="preset"):
        RangeBearingConfig.preset("lidar")


@pytest.mark.parametrize(
    "change",
    [
        {"max_range": 0.0},
        {"max_range": float("nan")},
        {"range_sigma": -0.1},
        {"bearing_sigma": float("inf")},
        {"drop_probability": 1.5},
        {"robots_occlude": 1},
    ],
)
def test_bad_fields_are_rejected_by_name(change):
    (name,) = change
    with pytest.raises(ValueError, match=name):
        RangeBearingConfig(**change)


def test_hand_computed_range_and_bearing_in_the_body_frame():
    poses = [[1.0, 1.0, math.pi / 2], [4.0, 5.0, 0.0]]
    seen = sense(PERFECT, poses, [0.1, 0.1], rng())
    assert pairs(seen) == [(0, 1), (1, 0)]
    assert seen.range.tolist() == pytest.approx([5.0, 5.0])
    # Robot 0 faces +y: the target at (3, 4) from it is 36.87° to its right.
    assert seen.bearing[0] == pytest.approx(math.atan2(4, 3) - math.pi / 2)
    assert seen.bearing[1] == pytest.approx(math.atan2(-4, -3))
    assert np.array_equal(seen.range, seen.true_range) and np.array_equal(seen.bearing, seen.true_bearing)
    assert pairs(seen.of(1)) == [(1, 0)] and len(seen.of(5)) == 0


def test_bearing_is_wrapped_to_minus_pi_exclusive():
    seen = sense(PERFECT, [[0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], [0.1, 0.1], rng())
    assert seen.bearing[0] == pytest.approx(math.pi) and seen.bearing[0] > 0
    noisy = sense(
        RangeBearingConfig.perfect(bearing_sigma=3.0),
        np.c_[rng().uniform(0, 5, (30, 2)), np.zeros(30)],
        np.zeros(30),
        rng(1),
    )
    assert np.all(noisy.bearing > -math.pi) and np.all(noisy.bearing <= math.pi)


def test_out_of_range_gives_nothing_and_the_edge_is_in():
    config = RangeBearingConfig.perfect(max_range=2.0)
    assert len(sense(config, [[0, 0, 0], [2.5, 0, 0]], [0.1, 0.1], rng())) == 0
    assert pairs(sense(config, [[0, 0, 0], [2.0, 0, 0]], [0.1, 0.1], rng())) == [(0, 1), (1, 0)]
    # Range is between centres, whatever the radii.
    assert len(sense(config, [[0, 0, 0], [2.1, 0, 0]], [1.0, 1.0], rng())) == 0


def test_a_robot_in_between_hides_the_ends_unless_robots_are_transparent():
    poses = [[0, 0, 0], [1.0, 0.15, 0], [2, 0, 0]]  # the middle one 0.15 m off the line
    assert (0, 2) not in pairs(sense(PERFECT, poses, [0.2, 0.2, 0.2], rng()))
    assert (0, 2) in pairs(sense(PERFECT, poses, [0.2, 0.1, 0.2], rng()))  # now it misses the line
    through = RangeBearingConfig.perfect(robots_occlude=False)
    assert (0, 2) in pairs(sense(through, poses, [0.2, 0.2, 0.2], rng()))
    # The observer's and the target's own discs never block.
    assert (0, 1) in pairs(sense(PERFECT, [[0, 0, 0], [0.5, 0, 0]], [1.0, 1.0], rng()))


def test_an_obstacle_in_between_blocks_circles_and_polygons():
    poses = [[0, 0, 0], [4, 0, 0]]
    radii = [0.2, 0.2]
    circle = Obstacles(circles=[[2.0, 0.3, 0.5]])
    assert len(sense(PERFECT, poses, radii, rng(), circle)) == 0
    assert len(sense(PERFECT, poses, radii, rng(), Obstacles(circles=[[2.0, 0.6, 0.5]]))) == 2  # clear
    assert len(sense(PERFECT, poses, radii, rng(), Obstacles(circles=[[2.0, 0.5, 0.5]]))) == 2  # grazes
    square = [(1.5, -0.5), (2.5, -0.5), (2.5, 0.5), (1.5, 0.5)]
    assert len(sense(PERFECT, poses, radii, rng(), Obstacles(polygons=[square]))) == 0
    assert len(sense(PERFECT, poses, radii, rng(), Obstacles(polygons=[square[::-1]]))) == 0  # clockwise
    above = [(1.5, 0.1), (2.5, 0.1), (2.0, 1.0)]
    assert len(sense(PERFECT, poses, radii, rng(), Obstacles(polygons=[above]))) == 2
    # Through two opposite corners (the diagonal) blocks; touching one corner does not.
    diagonal = [[0, 0, 0], [3, 3, 0]]
    assert (
        len(sense(PERFECT, diagonal, radii, rng(), Obstacles(polygons=[[(1, 1), (2, 1), (2, 2), (1, 2)]])))
        == 0
    )
    corner = [(2.0, 0.0), (3.0, -1.0), (3.0, -2.0)]
    assert len(sense(PERFECT, [[0, 0, 0], [4, 0, 0]], radii, rng(), Obstacles(polygons=[corner]))) == 2
    off = RangeBearingConfig.perfect(obstacles_occlude=False)
    assert len(sense(off, poses, radii, rng(), circle)) == 2


def test_obstacles_from_the_world_and_bad_shapes():
    obstacles = Obstacles.from_shapes(
        [CircleObstacle(2.0, 0.0, 0.5), PolygonObstacle(((5.5, -1), (6.5, -1), (6.5, 1), (5.5, 1)))]
    )
    assert len(obstacles) == 2
    seen = line_of_sight([[0, 0], [4, 0], [8, 0], [4, 3]], [0.1] * 4, obstacles)
    assert not seen[0, 1] and not seen[1, 2] and seen[0, 3] and seen[3, 2]
    with pytest.raises(ValueError, match="convex"):
        Obstacles(polygons=[[(0, 0), (2, 0), (1, 0.2), (2, 2), (0, 2)]])
    with pytest.raises(ValueError, match="radius"):
        Obstacles(circles=[[0, 0, -1]])
    with pytest.raises(TypeError, match="circle or a polygon"):
        Obstacles.from_shapes(["wall"])
    with pytest.raises(ValueError, match="shape"):
        sense(PERFECT, [[0, 0]], [0.1], rng())


def _blocked_oracle(a, b, discs, polygons):
    """One segment at a time, by another method: sample it finely, test each point for insideness."""
    t = np.linspace(0.0, 1.0, 4001)[1:-1, None]
    points = a + t * (b - a)
    for cx, cy, r in discs:
        if np.any(np.hypot(points[:, 0] - cx, points[:, 1] - cy) < r - 1e-6):
            return True
    for poly in polygons:
        p = np.asarray(poly)
        e = np.roll(p, -1, axis=0) - p
        side = e[:, 0] * (points[:, None, 1] - p[:, 1]) - e[:, 1] * (points[:, None, 0] - p[:, 0])
        if np.any(np.all(side > 1e-6, axis=1) | np.all(side < -1e-6, axis=1)):
            return True
    return False


def test_line_of_sight_agrees_with_a_sampling_oracle_on_random_scenes():
    gen = rng(11)
    for _ in range(12):
        n = 8
        xy = gen.uniform(0, 10, (n, 2))
        radii = gen.uniform(0.1, 0.5, n)
        circles = np.c_[gen.uniform(0, 10, (3, 2)), gen.uniform(0.2, 1.0, 3)]
        centre = gen.uniform(2, 8, 2)
        angles = np.sort(gen.uniform(0, 2 * np.pi, 5))
        polygon = centre + np.c_[np.cos(angles), np.sin(angles)] * gen.uniform(0.5, 1.5)
        seen = line_of_sight(xy, radii, Obstacles(circles, [polygon]))
        assert np.array_equal(seen, seen.T) and not seen.diagonal().any()
        for i in range(n):
            for j in range(i + 1, n):
                others = [(*xy[k], radii[k]) for k in range(n) if k not in (i, j)]
                expect = not _blocked_oracle(xy[i], xy[j], [*others, *circles], [polygon])
                assert seen[i, j] == expect, (i, j)


def test_dropout_rate_is_statistically_right():
    config = RangeBearingConfig.perfect(drop_probability=0.3)
    around = np.linspace(0, 2 * np.pi, 30, endpoint=False)
    poses = np.c_[10 * np.cos(around), 10 * np.sin(around), np.zeros(30)]
    possible = len(sense(PERFECT, poses, np.full(30, 0.1), rng()))
    assert possible == 30 * 29  # on a circle nobody hides anybody
    generator = rng(42)
    kept = sum(len(sense(config, poses, np.full(30, 0.1), generator)) for _ in range(20))
    trials = 20 * possible
    observed = 1 - kept / trials
    assert abs(observed - 0.3) < 4 * math.sqrt(0.3 * 0.7 / trials)


def test_noise_has_the_configured_spread():
    n = 40
    poses = np.c_[rng(3).uniform(0, 30, (n, 2)), rng(4).uniform(-3, 3, n)]
    seen = sense(
        RangeBearingConfig.typical(drop_probability=0.0, max_range=math.inf, robots_occlude=False),
        poses,
        np.full(n, 0.2),
        rng(5),
    )
    assert len(seen) == n * (n - 1)
    err_r = seen.range - seen.true_range
    err_b = np.angle(np.exp(1j * (seen.bearing - seen.true_bearing)))
    assert np.std(err_r) == pytest.approx(0.10, rel=0.1) and abs(np.mean(err_r)) < 0.01
    assert np.std(err_b) == pytest.approx(math.radians(5), rel=0.1) and abs(np.mean(err_b)) < 0.01
    epuck = sense(
        RangeBearingConfig.epuck(drop_probability=0.0, max_range=math.inf, robots_occlude=False),
        poses,
        np.full(n, 0.2),
        rng(5),
    )
    assert np.std(np.log(epuck.range / epuck.true_range)) == pytest.approx(0.7, rel=0.1)
    assert np.all(epuck.range >= 0)


def test_same_seed_same_readings():
    poses = np.c_[rng(8).uniform(0, 20, (25, 2)), rng(9).uniform(-3, 3, 25)]
    obstacles = Obstacles([[10, 10, 2]], [[(3, 3), (5, 3), (4, 5)]])
    a = sense(RangeBearingConfig.typical(), poses, np.full(25, 0.3), rng(1), obstacles)
    b = sense(RangeBearingConfig.typical(), poses, np.full(25, 0.3), rng(1), obstacles)
    c = sense(RangeBearingConfig.typical(), poses, np.full(25, 0.3), rng(2), obstacles)
    for field in ("observer", "target", "range", "bearing"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.range[: min(len(a), len(c))], c.range[: min(len(a), len(c))])
    assert np.all(np.diff(a.observer) >= 0)  # ordered by observer


def test_many_robots_stay_fast_enough_to_run_every_tick():
    n = 200
    poses = np.c_[rng(1).uniform(0, 40, (n, 2)), np.zeros(n)]
    seen = sense(RangeBearingConfig.typical(), poses, np.full(n, 0.2), rng(), Obstacles([[20, 20, 1]]))
    assert 0 < len(seen) < n * (n - 1)
