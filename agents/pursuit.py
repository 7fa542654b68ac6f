"""Tracking a moving reference point: pure pursuit with a feed-forward speed.

A follower's reference is its formation slot, a point that moves with the
(reconstructed) leader. The controller:

* speed: the slot's own speed plus a proportional term on the along-track
  error, so the follower catches up when behind and waits when ahead;
* steering: pure pursuit towards a lookahead point (the slot extrapolated
  ``lookahead_s`` ahead along its velocity, never closer than
  ``min_lookahead``), curvature ``κ = 2 sin α / L``;
* an Ackermann robot's curvature is clipped to ``1/min_turning_radius``
  (it loops round to a point it cannot turn to); a differential robot turns
  in place when the target is more than ``turn_in_place`` radians off its
  heading;
* a robot just past a slot that has stopped (a leader that braked harder than
  the robot can) backs into it, steering its rear by pure pursuit, within
  :data:`agents.pursuit_kernels.REVERSE_RADIUS` of it.

The arithmetic is one compiled loop over the robots (:func:`agents.pursuit_kernels.pursuit`).

>>> cfg = PursuitConfig(max_speed=1.0)
>>> v, w = pursuit_command(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.5, 0.0]), cfg)
>>> round(v, 3), round(w, 3)
(1.0, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class PursuitConfig:
    """Gains and limits of the tracking controller.

    Args:
        lookahead_s: how far ahead along the slot's velocity to aim, seconds.
        min_lookahead: shortest lookahead distance, metres.
        gain: along-track gain, 1/s.
        max_speed: the robot's top speed, m/s.
        min_turning_radius: 0 for a robot that can turn in place.
        turn_in_place: heading error beyond which a diff-drive robot rotates on
            the spot, radians.
        heading_gain: rotation rate per radian of heading error when turning in
            place, 1/s.
        stop_radius: within this distance of a slot that does not move, stop.
    """

    lookahead_s: float = 0.8
    min_lookahead: float = 0.4
    gain: float = 1.0
    max_speed: float = 1.0
    min_turning_radius: float = 0.0
    turn_in_place: float = math.pi / 2
    heading_gain: float = 2.0
    stop_radius: float = 0.05

    def __post_init__(self) -> None:
        for name in ("lookahead_s", "min_lookahead", "gain", "max_speed", "heading_gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.min_turning_radius < 0:
            raise ValueError(f"min_turning_radius must be >= 0, got {self.min_turning_radius}")


def load_kernels() -> None:
    """Load the controller's compiled loop now (on a fresh install, compile it: about a second),
    not when the robot first follows: a process paced by the wall clock (``swarm agent``) calls it
    before its clock starts, since with leadership its robot may first follow mid-run."""
    from agents import pursuit_kernels  # noqa: F401  (numba: imported here, not with the brains)


@dataclass(frozen=True)
class PursuitGains:
    """Many robots' :class:`PursuitConfig` as one table, a row per robot, for :func:`pursuit_commands`.

    Attributes:
        table: ``(k, 8)`` the fields of each robot's config, in :class:`PursuitConfig`'s order
            (the columns :mod:`agents.pursuit_kernels` names).
    """

    table: NDArray[np.float64]

    def __post_init__(self) -> None:
        # numba, loaded when the first gains are stacked (a run's, a follower's), not with the brains
        from agents import pursuit_kernels

        columns = pursuit_kernels.COLUMNS
        if self.table.ndim != 2 or self.table.shape[1] != columns:
            raise ValueError(f"the gains table must be (k, {columns}), got {self.table.shape}")

    @classmethod
    def stack(cls, configs: Sequence[PursuitConfig]) -> PursuitGains:
        """One row per config, in order."""
        rows = [[float(getattr(c, f.name)) for f in fields(PursuitConfig)] for c in configs]
        return cls(np.array(rows, dtype=np.float64).reshape(len(rows), len(fields(PursuitConfig))))


def pursuit_commands(
    pose: NDArray[np.float64],
    slot: NDArray[np.float64],
    slot_velocity: NDArray[np.float64],
    gains: PursuitGains,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The body twists ``(v, ω)``, each ``(k,)``, that bring ``k`` robots onto their moving slots.

    The controller of the module docstring, row by row: ``pose`` is ``(k, 3)``,
    ``slot`` and ``slot_velocity`` ``(k, 2)``, ``gains`` has ``k`` rows.
    """
    from agents.pursuit_kernels import pursuit  # loaded with the gains: only a lookup here

    k = len(pose)
    v, omega = np.empty(k), np.empty(k)
    pursuit(pose, slot, slot_velocity, gains.table, v, omega)
    return v, omega


def pursuit_command(
    pose: NDArray[np.float64],
    slot: NDArray[np.float64],
    slot_velocity: NDArray[np.float64],
    config: PursuitConfig,
) -> tuple[float, float]:
    """The body twist ``(v, ω)`` that brings one robot at ``pose`` onto a moving ``slot``.

    :func:`pursuit_commands` for a single robot.

    Args:
        pose: ``(x, y, θ)`` of the robot.
        slot: ``(x, y)`` where it should be now.
        slot_velocity: ``(vx, vy)`` of the slot.
        config: gains and limits.
    """
    v, omega = pursuit_commands(
        np.asarray(pose, dtype=np.float64)[None],
        np.asarray(slot, dtype=np.float64)[None],
        np.asarray(slot_velocity, dtype=np.float64)[None],
        PursuitGains.stack([config]),
    )
    return float(v[0]), float(omega[0])
