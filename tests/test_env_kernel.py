"""The environment's compiled observations (swarm.env.kernels) against the numpy they replaced."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.env.actions import ActionScale
from swarm.env.spaces import Observer, Situation, nearest, observation_fields

COORD = st.floats(-50.0, 50.0, allow_nan=False, width=64)
ANGLE = st.floats(-10.0, 10.0, allow_nan=False, width=64)


def reference(s: Situation, scale: ActionScale, distance: float, window: int, neighbours: int) -> np.ndarray:
    """The observations as whole-array numpy built them: every vector a complex number, turned into
    the robot's frame and scaled by one product with ``e^{−iθ}·f``, then the scalars and flags."""
    n = len(s.pose)
    near = min(neighbours, n - 1)
    count = 3 + window + neighbours
    factor = np.full((n, count), 1.0 / distance)
    factor[:, 0] = factor[:, 2] = 1.0 / scale.v_max

    def z(xy):
        return xy[..., 0] + 1j * xy[..., 1]

    here, heading = z(s.odometry_pose[:, :2]), s.odometry_pose[:, 2]
    vectors = np.zeros((n, count), dtype=np.complex128)
    vectors[:, 0] = z(s.odometry_velocity[:, :2])
    vectors[:, 1] = z(s.slot) - here
    vectors[:, 2] = z(s.slot_velocity)
    vectors[:, 3 : 3 + window] = z(s.path) - here[:, None]
    turn = np.exp(-1j * heading)
    own = 3 + window
    vectors[:, :own] *= turn[:, None] * factor[:, :own]
    if s.sightings is not None:
        vectors[:, own : own + near] = s.sightings[0][:, :near] * factor[:, own : own + near]
    elif near:
        vectors[:, own : own + near] = nearest(z(s.pose[:, :2]), near)[1]
        vectors[:, own:] *= np.exp(-1j * s.pose[:, 2])[:, None] * factor[:, own:]
    out = np.zeros((n, len(observation_fields(window, neighbours))))
    v = count
    out[:, : 2 * v] = vectors.view(np.float64)
    out[:, 2 * v] = s.odometry_velocity[:, 2] / scale.yaw_max
    out[:, 2 * v + 1], out[:, 2 * v + 2] = turn.real, -turn.imag
    out[:, 2 * v + 3], out[:, 2 * v + 4], out[:, 2 * v + 5] = s.is_leader, s.is_controlled, s.is_alive
    out[:, 2 * v + 6] = scale.is_ackermann
    out[:, 2 * v + 7 : 2 * v + 7 + near] = 1.0 if s.sightings is None else s.sightings[1][:, :near]
    return np.clip(out, -1.0, 1.0).astype(np.float32)


def situations(n: int, window: int, sightings: bool):
    rows = lambda k: arrays(np.float64, (n, k), elements=COORD)  # noqa: E731
    poses = st.tuples(rows(2), arrays(np.float64, (n, 1), elements=ANGLE)).map(np.hstack)
    flags = arrays(np.bool_, (n,))
    seen = st.none()
    if sightings:
        seen = st.tuples(
            st.tuples(rows(n - 1), rows(n - 1)).map(lambda xy: xy[0] + 1j * xy[1]),
            arrays(np.bool_, (n, n - 1)),
        )
    return st.builds(
        Situation,
        poses,
        rows(3),
        flags,
        flags,
        flags,
        rows(2),
        rows(2),
        arrays(np.float64, (n, window, 2), elements=COORD),
        poses,
        rows(3),
        seen,
    )


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(st.integers(1, 7), st.integers(0, 3), st.integers(0, 5), st.booleans()).flatmap(
        lambda p: st.tuples(st.just(p), situations(p[0], p[1], p[3] and p[0] > 1))
    ),
    st.floats(0.5, 5.0),
)
def test_the_compiled_observations_are_the_numpy_ones(case, distance):
    """The same float32 numbers, to one unit in the last place and 1e-15 (numpy's complex products
    take fused multiply-adds where the CPU has them, the loop does not: they part in the last bits
    of a cancellation), for any poses, slots, paths, flags and neighbours, seen or not."""
    (n, window, neighbours, _), s = case
    rng = np.random.default_rng(n)
    scale = ActionScale(
        rng.uniform(0.2, 2.0, n),
        rng.uniform(0.5, 4.0, n),
        rng.uniform(0.2, 2.0, n),
        rng.random(n) < 0.5,
        rng.uniform(0.1, 1.0, n),
        rng.uniform(0.1, 1.0, n),
    )
    got = Observer(scale, distance, window, neighbours)(s)
    want = reference(s, scale, distance, window, neighbours)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=float(np.finfo(np.float32).eps), atol=1e-15)
