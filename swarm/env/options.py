"""The environment's options and reward weights, validated: every bad one is an error naming it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from comms import checks
from swarm.scenario.spec import toml_value

CONTROLLED = ("followers", "leader", "all")
RENDER_MODES = ("human", "rgb_array")

BASE_SET = ('comms.transport="local"', "output.log=false", "output.plot=false", "output.gif=false")
"""Set before the caller's ``set``: the in-process bus (``set`` may ask for Zenoh), and no files."""

PHYSICS = {"scenario": (), "fast": ("world.dt=0.1", "world.substeps=1")}
"""The ``physics`` option: the scenario's own ticks (10 ms, two physics substeps, as shipped), or
``fast``, one tick of 0.1 s with one substep: the IMU's own period (10 Hz), so every tick carries
one sample, one symbol and one control step, and a step of the environment covers MPE's and
VMAS's ``dt``. It is the same simulator on coarser ticks, not another model: a test holds its
paths and errors to the shipped ticks' (tests/test_env.py). Set between :data:`BASE_SET` and
the caller's ``set``, which may still change either key."""


@dataclass(frozen=True)
class Weights:
    """The reward's weights (see the module's table); each finite and at least 0.

    Args:
        formation: per metre from the slot, per second.
        progress: a leader's forward speed as a fraction of its top speed, per second.
        collision: per contact begun.
        effort: per unit of mean squared action, per second.
    """

    formation: float = 1.0
    progress: float = 1.0
    collision: float = 1.0
    effort: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            checks.nonnegative(f"weights.{f.name}", getattr(self, f.name))


@dataclass(frozen=True)
class Options:
    """The environment's options, validated; see the module's documentation for each."""

    robots: int | None = None
    controlled: str = "followers"
    weights: Weights = Weights()
    max_cycles: int | None = None
    ticks: int = 1
    window: int = 8
    neighbours: int = 4
    distance: float = 4.0
    collision_limit: int | None = 20
    lost_distance: float | None = 5.0
    render_mode: str | None = None
    physics: str = "scenario"
    set: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.robots is not None:
            checks.whole("robots", self.robots, least=1)
        if self.controlled not in CONTROLLED:
            raise ValueError(f"controlled must be one of {', '.join(CONTROLLED)}, got {self.controlled!r}")
        if self.max_cycles is not None:
            checks.whole("max_cycles", self.max_cycles, least=1)
        checks.whole("ticks", self.ticks, least=1)
        checks.whole("window", self.window, least=1)
        checks.whole("neighbours", self.neighbours)
        checks.positive("distance", self.distance)
        if self.collision_limit is not None:
            checks.whole("collision_limit", self.collision_limit, least=1)
        if self.lost_distance is not None:
            checks.positive("lost_distance", self.lost_distance)
        if self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {', '.join(PHYSICS)}, got {self.physics!r}")
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be None or one of {', '.join(RENDER_MODES)}, got {self.render_mode!r}"
            )

    @classmethod
    def parse(cls, given: Mapping[str, Any]) -> Options:
        """Options from keywords: ``weights`` as a mapping, ``set`` as a mapping or ``KEY=VALUE`` strings.

        Raises:
            TypeError: an unknown option (named) or a ``set`` of the wrong kind.
            ValueError: a value out of range (named).
        """
        names = [f.name for f in fields(cls)]
        values = dict(given)
        if "max_steps" in values:  # this environment's name for it before PettingZoo's
            if "max_cycles" in values:
                raise TypeError("give max_cycles or its alias max_steps, not both")
            values["max_cycles"] = values.pop("max_steps")
        for name in values:
            if name not in names:
                raise TypeError(f"unknown environment option {name!r} (options: {', '.join(names)})")
        if "weights" in values and not isinstance(values["weights"], Weights):
            weights = values["weights"]
            if not isinstance(weights, Mapping):
                raise TypeError(f"weights must be a mapping of weight names to numbers, got {weights!r}")
            known = [f.name for f in fields(Weights)]
            for name in weights:
                if name not in known:
                    raise TypeError(f"unknown reward weight {name!r} (weights: {', '.join(known)})")
            values["weights"] = Weights(**weights)
        if "set" in values:
            values["set"] = _assignments(values["set"])
        return cls(**values)


def _assignments(value: object) -> tuple[str, ...]:
    """Scenario overrides as ``KEY=VALUE`` strings, from a mapping or a sequence of such strings."""
    if isinstance(value, Mapping):
        return tuple(f"{key}={toml_value(item)}" for key, item in value.items())
    if isinstance(value, Sequence) and not isinstance(value, str) and all(isinstance(v, str) for v in value):
        return tuple(value)
    raise TypeError(
        f"set must be a mapping of scenario keys to values or a list of 'KEY=VALUE' strings, got {value!r}"
    )
