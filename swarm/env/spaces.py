"""The environment's observations and its global state, for all robots at once.

Arrays with one row per robot: whole-array numpy for the neighbours and the
state, one compiled loop for the observations (:mod:`swarm.env.kernels`), so the
environment's own cost per step stays small whatever the swarm's size (the
simulator, :meth:`swarm.run.runner.Run.step`, is the expensive part). The layout
of an observation is :func:`observation_fields`; :mod:`swarm.env.core` documents
what each field means; the actions are :mod:`swarm.env.actions`'.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from swarm.env.actions import ActionScale
from swarm.sim.range_bearing import RangeBearingReadings

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def observation_fields(window: int, neighbours: int) -> tuple[str, ...]:
    """The fields of an observation, in order: first every vector, then every scalar.

    The vectors (each ``x`` ahead, ``y`` to the left in the robot's frame): its
    velocity, its slot and the slot's velocity, the path window (oldest first),
    the neighbours (nearest first). The scalars: its yaw rate, its heading's cos
    and sin, its four flags, then whether each neighbour is there. (Vectors
    first, so that all of them turn into the robots' frames as one block.)

    >>> observation_fields(1, 1)
    ... # doctest: +NORMALIZE_WHITESPACE
    ('v_forward', 'v_left', 'slot_x', 'slot_y', 'slot_vx', 'slot_vy', 'path_0_x', 'path_0_y',
     'neighbour_0_x', 'neighbour_0_y', 'yaw_rate', 'cos_heading', 'sin_heading', 'is_leader',
     'is_controlled', 'is_alive', 'is_ackermann', 'neighbour_0_present')
    """
    vectors = ("v_forward", "v_left", "slot_x", "slot_y", "slot_vx", "slot_vy")
    path = tuple(f"path_{k}_{axis}" for k in range(window) for axis in "xy")
    near = tuple(f"neighbour_{k}_{axis}" for k in range(neighbours) for axis in "xy")
    scalars = (
        "yaw_rate",
        "cos_heading",
        "sin_heading",
        "is_leader",
        "is_controlled",
        "is_alive",
        "is_ackermann",
    )
    present = tuple(f"neighbour_{k}_present" for k in range(neighbours))
    return vectors + path + near + scalars + present


TREE_FROM = 48
"""Robots from which :func:`nearest` builds a k-d tree rather than sorting a distance matrix."""


def nearest(position: ComplexArray, k: int) -> tuple[NDArray[np.intp], ComplexArray]:
    """The ``k`` nearest other robots of each robot, nearest first, and where they are from it.

    ``position`` is ``(n,)`` complex, ``x + iy``. Returns ``(indices, offsets)``,
    both ``(n, min(k, n - 1))``: ``offsets[i, j]`` is the ``j``-th nearest robot's
    position minus robot ``i``'s. A small swarm sorts its ``(n, n)`` matrix of
    offsets by length (a few numpy calls, and the offsets come with it); from
    :data:`TREE_FROM` robots a k-d tree is built and queried for all at once,
    ``O(n log n)`` where the matrix is ``O(n²)`` (four times faster at 100
    robots). Ties go to the lower index.

    >>> idx, offsets = nearest(np.array([0.0, 1.0, 3.0 + 0j]), 5)
    >>> idx.tolist(), offsets.real.tolist()
    ([[1, 2], [0, 2], [1, 0]], [[1.0, 3.0], [-1.0, 2.0], [-2.0, -3.0]])
    """
    n = len(position)
    k = min(k, n - 1)
    if k <= 0:
        return np.zeros((n, 0), dtype=np.intp), np.zeros((n, 0), dtype=np.complex128)
    if n >= TREE_FROM:
        points = np.column_stack([position.real, position.imag])
        _, idx = cKDTree(points).query(points, k=list(range(2, k + 2)))  # the 1st nearest is itself
        idx = idx.astype(np.intp)
        return idx, position[idx] - position[:, None]
    offsets = position - position[:, None]  # [i, j]: robot j seen from robot i
    rows, itself = _square(n)
    idx = (np.abs(offsets) + itself).argsort(axis=1, kind="stable")[:, :k]  # np.argsort's dispatch costs more
    return idx, offsets[rows, idx]


@functools.cache
def _square(n: int) -> tuple[NDArray[np.intp], FloatArray]:
    """For an ``(n, n)`` matrix: the row indices as a column, and ``inf`` on the diagonal (0 elsewhere).

    Read-only: cached, and shared by every call.
    """
    rows = np.arange(n, dtype=np.intp)[:, None]
    itself = np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    rows.setflags(write=False)
    itself.setflags(write=False)
    return rows, itself


class Situation(NamedTuple):
    """What the observations, rewards and state are made of, one row per robot.

    Two views of each robot's motion: the world's truth (``pose``, ``velocity``,
    which the global state and the renderer use) and the robot's own odometry
    (``odometry_pose``, ``odometry_velocity``, in its odometry frame, the one its
    brain's slot and path are in: what its observation is made of). With the
    ``perfect`` odometry preset they are the same arrays.

    An environment's situations are views of its live state (the same arrays
    every step), to be read before the next step.

    A named tuple, not a frozen dataclass: it is built every step, and a frozen
    dataclass's ``__init__`` costs several microseconds.

    Attributes:
        pose: ``(n, 3)`` ``x, y, θ``, true.
        velocity: ``(n, 3)`` ``vx, vy, ω``, true.
        is_leader, is_controlled, is_alive: ``(n,)`` role flags.
        slot: ``(n, 2)`` where each robot's formation slot is now.
        slot_velocity: ``(n, 2)`` how fast its slot moves.
        path: ``(n, window, 2)`` the last points of its reconstructed path of slots, oldest first.
        odometry_pose: ``(n, 3)`` ``x, y, θ`` as the robot's brain has it (its odometry, or that
            fused with its gyro: :meth:`swarm.run.runner.Run.own_poses`).
        odometry_velocity: ``(n, 3)`` ``vx, vy, ω``: its odometry's speed along that heading.
    """

    pose: FloatArray
    velocity: FloatArray
    is_leader: NDArray[np.bool_]
    is_controlled: NDArray[np.bool_]
    is_alive: NDArray[np.bool_]
    slot: FloatArray
    slot_velocity: FloatArray
    path: FloatArray
    odometry_pose: FloatArray
    odometry_velocity: FloatArray
    sightings: tuple[ComplexArray, NDArray[np.bool_]] | None = None


def sighted(readings: RangeBearingReadings | None, n: int, k: int) -> tuple[ComplexArray, NDArray[np.bool_]]:
    """Each robot's ``k`` nearest sightings in its range-and-bearing readings, nearest (as measured) first.

    Returns ``(offsets, present)``, both ``(n, k)``: where each sighted robot is
    in the observer's body frame (``range·e^{i·bearing}``, x ahead, y left) and
    whether there is a sighting there (fewer robots in sight, or none read yet).

    >>> from swarm.sim.range_bearing import RangeBearingConfig, sense
    >>> poses = np.array([[0.0, 0.0, np.pi / 2], [0.0, 2.0, 0.0], [0.0, 5.0, 0.0]])  # robot 1 hides 2 from 0
    >>> readings = sense(RangeBearingConfig.perfect(), poses, [0.2] * 3, np.random.default_rng(0))
    >>> offsets, present = sighted(readings, 3, 2)
    >>> np.round(offsets[0], 6).tolist(), present.tolist()
    ([(2+0j), 0j], [[True, False], [True, True], [True, False]])
    """
    offsets = np.zeros((n, k), dtype=np.complex128)
    present = np.zeros((n, k), dtype=bool)
    if readings is None or not len(readings) or k == 0:
        return offsets, present
    order = np.lexsort((readings.range, readings.observer))  # by observer, then by range
    observer = readings.observer[order]
    rank = np.arange(len(order)) - np.searchsorted(observer, observer)  # its place among its observer's
    kept = rank < k
    picked = order[kept]
    rows, cols = observer[kept], rank[kept]
    offsets[rows, cols] = readings.range[picked] * np.exp(1j * readings.bearing[picked])
    present[rows, cols] = True
    return offsets, present


STATE_FIELDS = (
    "x",
    "y",
    "cos_heading",
    "sin_heading",
    "vx",
    "vy",
    "yaw_rate",
    "slot_x",
    "slot_y",
    "is_leader",
    "is_alive",
    "has_slot",
)
"""The columns of :func:`global_state`, per robot."""


def global_state(
    s: Situation, arena: tuple[float, float], scale: ActionScale, has_slot: NDArray[np.bool_]
) -> NDArray[np.float32]:
    """The whole swarm in the arena's frame, robot after robot: what a centralised critic sees.

    Positions (the robot's and its slot's) are mapped from the arena onto
    ``[-1, 1]``, velocities divided by the robot's top speed, its yaw rate by
    its fastest turn, then the role flags; every value clipped to ``[-1, 1]``.
    Unlike an observation it is not relative to anyone, and it uses the true
    poses: a critic trained centrally may know what no robot does.

    >>> pose, velocity = np.array([[10.0, 5.0, 0.0]]), np.zeros((1, 3))
    >>> s = Situation(pose, velocity, np.array([True]), np.array([False]), np.array([True]),
    ...               np.array([[10.0, 5.0]]), np.zeros((1, 2)), np.zeros((1, 1, 2)), pose, velocity)
    >>> scale = ActionScale(np.ones(1), np.ones(1), np.ones(1), np.zeros(1, bool), np.ones(1), np.ones(1))
    >>> global_state(s, (20.0, 10.0), scale, np.array([False])).tolist()
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0]
    """
    half = np.array(arena, dtype=np.float64) / 2.0
    out = np.empty((len(s.pose), len(STATE_FIELDS)))
    out[:, 0:2] = s.pose[:, :2] / half - 1.0
    out[:, 2], out[:, 3] = np.cos(s.pose[:, 2]), np.sin(s.pose[:, 2])
    out[:, 4:6] = s.velocity[:, :2] / scale.v_max[:, None]
    out[:, 6] = s.velocity[:, 2] / scale.yaw_max
    out[:, 7:9] = s.slot / half - 1.0
    out[:, 9], out[:, 10], out[:, 11] = s.is_leader, s.is_alive, has_slot
    return np.minimum(np.maximum(out, -1.0), 1.0).astype(np.float32).ravel()


class Observer:
    """Turns a :class:`Situation` into every robot's observation, ``(n, len(observation_fields(...)))``.

    Positions are relative to the robot, in its own frame, divided by ``distance``
    (m); velocities are divided by its top speed, its yaw rate by its fastest
    turn; everything is clipped to ``[-1, 1]``. Missing neighbours (fewer robots
    than ``neighbours``) are zeros with ``present = 0``. The rows are written by one
    compiled loop (:func:`swarm.env.kernels.observe`); the neighbours are found here
    (:func:`nearest`, or the sensor's :func:`sighted`).

    Args:
        scale: the robots' limits.
        distance: m, the scale of positions.
        window: points of the path window.
        neighbours: neighbours observed.
    """

    def __init__(self, scale: ActionScale, distance: float, window: int, neighbours: int) -> None:
        from swarm.env import kernels  # numba: loaded with the first observer, not with the registry

        n = len(scale.v_max)
        self.n, self.window, self.neighbours = n, window, neighbours
        self.near = min(neighbours, n - 1)
        self.size = len(observation_fields(window, neighbours))
        self._kernel = kernels.observe
        self._inverse_speed = 1.0 / np.asarray(scale.v_max, dtype=np.float64)
        self._inverse_yaw = 1.0 / np.asarray(scale.yaw_max, dtype=np.float64)
        self._inverse_distance = 1.0 / float(distance)
        self._is_ackermann = np.asarray(scale.is_ackermann, dtype=bool)

    def __call__(self, s: Situation) -> NDArray[np.float32]:
        """The observations of ``s``, one row per robot, float32.

        A robot's own motion, its slot and its path come from its odometry (its
        brain's frame). Its neighbours are its range-and-bearing sightings when
        ``s`` has them (:func:`sighted`); else where they truly are from it, in
        its true body frame: what a perfect sensor with no range limit measures.
        """
        if s.sightings is not None:
            near = _pairs(s.sightings[0][:, : self.near])
            present = s.sightings[1]
        else:
            near = _pairs(nearest(_complex(s.pose), self.near)[1])
            present = np.ones((self.n, 0), dtype=bool)  # unread: every neighbour found is there
        out = np.empty((self.n, self.size), dtype=np.float32)
        self._kernel(
            s.odometry_pose,
            s.odometry_velocity,
            s.slot,
            s.slot_velocity,
            s.path,
            s.pose[:, 2],
            near,
            s.sightings is not None,
            present,
            s.is_leader,
            s.is_controlled,
            s.is_alive,
            self._is_ackermann,
            self._inverse_speed,
            self._inverse_yaw,
            self._inverse_distance,
            out,
        )
        return out


def _pairs(z: ComplexArray) -> FloatArray:
    """``(n, k)`` complex numbers as ``(n, k, 2)`` pairs ``(x, y)``: a view where they are contiguous."""
    return np.ascontiguousarray(z).view(np.float64).reshape(*z.shape, 2)


def _complex(xy: FloatArray) -> ComplexArray:
    """The first two columns of ``(n, ≥ 2)`` rows as ``(n,)`` complex ``x + iy`` (a copy of the two)."""
    return np.ascontiguousarray(xy[:, :2]).view(np.complex128)[:, 0]
