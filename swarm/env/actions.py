"""The environment's actions: each robot's normalised ``[-1, 1]²`` action to the twist it asks for, and back.

An action is scaled by the robot's own limits (:class:`ActionScale`), so one
policy output means the same effort on a diff drive and on a car.

Example: a differential robot (1 m/s, 0.3 m track) and a car (1.5 m/s, 0.3 m
wheelbase, 0.6 rad steering), both asked for full speed and full left turn:

    >>> from swarm.sim.kinematics import AckermannLimits, DiffDriveLimits, Fleet
    >>> scale = ActionScale.of(Fleet([DiffDriveLimits(), AckermannLimits(max_steer=0.6)]))
    >>> v, omega = to_twist(np.array([[1.0, 1.0], [1.0, 1.0]]), scale)
    >>> v.tolist(), np.round(omega, 3).tolist()
    ([1.0, 1.5], [6.667, 3.421])
    >>> np.round(from_twist(v, omega, scale, steer_held=np.zeros(2)), 6).tolist()
    [[1.0, 1.0], [1.0, 1.0]]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.run.indexing import as_rows
from swarm.sim.kinematics import STEER_HOLD_SPEED, AckermannLimits, Fleet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ActionScale:
    """Each robot's limits as the actions are scaled by them, ``(n,)`` arrays.

    Attributes:
        v_max: fastest forward speed, m/s.
        v_reverse: fastest reverse speed, m/s, positive (a diff drive's is its ``v_max``).
        yaw_max: fastest yaw rate, rad/s: a diff drive turning in place, a car at full
            speed and full lock (used to normalise the observed yaw rate).
        is_ackermann: car-like robots, whose second action is the steering angle.
        wheelbase: a car's wheelbase, m (1 for diff drives, where it does not apply).
        max_steer: a car's steering limit, rad (1 for diff drives, where it does not apply).
    """

    v_max: FloatArray
    v_reverse: FloatArray
    yaw_max: FloatArray
    is_ackermann: NDArray[np.bool_]
    wheelbase: FloatArray
    max_steer: FloatArray

    @classmethod
    def of(cls, fleet: Fleet) -> ActionScale:
        """The scale of a fleet's robots, from their kinematic limits."""
        yaw = [
            item.max_speed * np.tan(item.max_steer) / item.wheelbase
            if isinstance(item, AckermannLimits)
            else item.max_yaw_rate
            for item in fleet.limits
        ]
        car = fleet.is_ackermann
        return cls(
            v_max=fleet.max_speed.copy(),
            v_reverse=np.where(car, -fleet.min_speed, fleet.max_speed),
            yaw_max=np.array(yaw, dtype=np.float64),
            is_ackermann=car.copy(),
            wheelbase=np.where(car, fleet.wheelbase, 1.0),
            max_steer=np.where(car, fleet.max_steer, 1.0),
        )


def to_twist(actions: FloatArray, scale: ActionScale, clipped: bool = False) -> tuple[FloatArray, FloatArray]:
    """Normalised actions ``(n, 2)`` in ``[-1, 1]`` → the body twists ``(v, omega)`` the fleet is asked for.

    ``actions[:, 0]`` is the speed: ``+1`` full ahead, ``-1`` full reverse (a car's
    reverse is its ``min_speed``; 0 where it has none), linear on either side of
    stop. ``actions[:, 1]`` is the turn: a diff drive's yaw rate as a fraction of
    its turn in place; a car's steering angle as a fraction of its lock, turned
    into the yaw rate ``v·tan(δ)/L`` that :class:`swarm.sim.kinematics.Fleet` steers
    back to exactly that angle. Values outside ``[-1, 1]`` are clipped, unless
    ``clipped`` says they are in it already (the environment's are).
    """
    a = actions if clipped else np.clip(actions, -1.0, 1.0)
    speed, turn = a[:, 0], a[:, 1]
    v = speed * np.where(speed >= 0.0, scale.v_max, scale.v_reverse)
    car_omega = v * np.tan(turn * scale.max_steer) / scale.wheelbase
    return v, np.where(scale.is_ackermann, car_omega, turn * scale.yaw_max)


def from_twist(v: FloatArray, omega: FloatArray, scale: ActionScale, steer_held: FloatArray) -> FloatArray:
    """Body twists → the normalised actions ``(n, 2)`` that ask for them (:func:`to_twist` inverted).

    A car standing (``|v|`` at most :data:`swarm.sim.kinematics.STEER_HOLD_SPEED`) has no
    steering angle in its twist; it keeps ``steer_held`` (rad), the angle its
    fleet is holding.
    """
    a0 = np.where(v >= 0.0, v / scale.v_max, v / np.maximum(scale.v_reverse, 1e-12))
    moving = np.abs(v) > STEER_HOLD_SPEED
    steer = np.where(moving, np.arctan(scale.wheelbase * omega / np.where(moving, v, 1.0)), steer_held)
    a1 = np.where(scale.is_ackermann, steer / scale.max_steer, omega / scale.yaw_max)
    return np.clip(np.stack([a0, a1], axis=-1), -1.0, 1.0)


class ActionReader:
    """Reads a step's ``{agent: action}`` mapping into an ``(n, 2)`` array by robot, checking every action.

    Args:
        agents: the environment's possible agents, in order.
        robots: the robot each of them drives.
        n: robots in the swarm.
    """

    def __init__(self, agents: list[str], robots: NDArray[np.intp], n: int) -> None:
        self.agents, self.robots, self.n = agents, robots, n
        self.rows = as_rows(robots)
        self.index = {name: k for k, name in enumerate(agents)}
        self.everyone = np.zeros(n, dtype=bool)  # every agent given an action: the usual case
        self.everyone[robots] = True
        self.everyone.setflags(write=False)

    def __call__(self, actions: Mapping[str, Any]) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The actions clipped to the box, by robot, and which robots were given one.

        Raises:
            TypeError: ``actions`` is not a mapping.
            ValueError: an unknown agent, or an action that is not two finite numbers.
        """
        if not isinstance(actions, Mapping):
            raise TypeError(
                f"actions must be a mapping of agent names to actions, got {type(actions).__name__}"
            )
        action = np.zeros((self.n, 2))
        if not actions:
            return action, np.zeros(self.n, dtype=bool)
        names = list(actions)
        everyone = names == self.agents  # the usual case: every agent, in order
        for name in () if everyone else names:
            if name not in self.index:
                raise ValueError(f"unknown agent {name!r} (agents: {', '.join(self.agents)})")
        try:
            values = np.asarray(list(actions.values()), dtype=np.float64)
        except (TypeError, ValueError):
            values = np.zeros(0)
        if values.shape != (len(names), 2) or np.count_nonzero(np.isfinite(values)) != values.size:
            bad = next(
                (n for n in names if np.shape(actions[n]) != (2,) or not np.all(np.isfinite(actions[n]))),
                names[0],
            )
            raise ValueError(f"the action of {bad!r} must be two finite numbers, got {actions[bad]!r}")
        rows = self.rows if everyone else self.robots[[self.index[name] for name in names]]
        action[rows] = np.clip(values, -1.0, 1.0)  # the box
        if everyone:
            return action, self.everyone
        given = np.zeros(self.n, dtype=bool)
        given[rows] = True
        return action, given

    def from_rows(self, rows: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """:meth:`__call__` for every agent's action as a row of ``rows`` (``(agents, 2)``, in the
        order of the agents): the actions clipped to the box, by robot, and every agent's robot.

        Raises:
            ValueError: ``rows`` is not a row of two finite numbers per agent.
        """
        values = np.asarray(rows, dtype=np.float64)
        if values.shape != (len(self.agents), 2) or np.count_nonzero(np.isfinite(values)) != values.size:
            raise ValueError(
                f"actions must be {len(self.agents)} rows of two finite numbers, got shape {values.shape}"
            )
        action = np.zeros((self.n, 2))
        action[self.rows] = np.clip(values, -1.0, 1.0)  # the box
        return action, self.everyone
