"""A scenario's robots without their brains: the world, the leader's motion, the IMUs.

Everything of a run that the simulator owns, built in one place so that
``swarm run`` (:class:`swarm.run.runner.Run`) and the world of ``swarm world``
(:mod:`swarm.procs.world`) are the same plant: the same bodies at the same start
poses, the same motion source and the same IMUs, drawing from the run's
generator in the same order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from agents.formation import formation_offsets
from swarm.scenario.schema import ScenarioError
from swarm.scenario.spec import Scenario, robot_limits
from swarm.sim.imu import NOISE_TERMS, ImuArray, ImuConfig
from swarm.sim.kinematics import Fleet
from swarm.sim.motion import make_motion
from swarm.sim.odometry import OdometryConfig, OdometryReadout, WheelOdometry
from swarm.sim.range_bearing import Obstacles, RangeBearingConfig, RangeBearingSensors
from swarm.sim.world import CircleObstacle, PolygonObstacle, RobotBody, World


def with_overrides(scenario: Scenario, seed: int | None, duration: float | None) -> Scenario:
    """``scenario`` with its seed and duration replaced where given (its source kept)."""
    out = replace(
        scenario,
        seed=scenario.seed if seed is None else seed,
        duration=scenario.duration if duration is None else duration,
    )
    object.__setattr__(out, "source", scenario.source)  # replace() does not copy it
    return out


def start_poses(scenario: Scenario) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Start poses ``(n, 3)`` and each robot's slot in the leader's start frame ``(n, 2)``.

    The leader starts where its spec says (the arena's centre, facing +x, if
    not given). A follower with no start pose starts in its formation slot,
    facing the leader's way; a follower with one keeps it, and its slot is
    where it stands relative to the leader.
    """
    robots = scenario.expanded_robots()
    lead = scenario.leader.robot
    w, h = scenario.world.arena
    leader_pose = np.array(robots[lead].start if robots[lead].start is not None else (w / 2, h / 2, 0.0))
    followers = [i for i in range(len(robots)) if i != lead]
    f = scenario.formation
    slots = formation_offsets(f.shape, len(followers), f.spacing, f.offsets if f.offsets else None)
    c, s = math.cos(leader_pose[2]), math.sin(leader_pose[2])
    poses = np.zeros((len(robots), 3))
    offsets = np.zeros((len(robots), 2))
    poses[lead] = leader_pose
    for slot, i in zip(slots, followers, strict=True):
        if robots[i].start is not None:
            poses[i] = robots[i].start
            d = poses[i, :2] - leader_pose[:2]
            offsets[i] = (c * d[0] + s * d[1], -s * d[0] + c * d[1])
        else:
            offsets[i] = slot
            poses[i] = (
                leader_pose[0] + c * slot[0] - s * slot[1],
                leader_pose[1] + s * slot[0] + c * slot[1],
                leader_pose[2],
            )
    return poses, offsets


def imu_config(scenario: Scenario) -> ImuConfig:
    """Every robot's IMU, as the scenario's ``[imu]`` table says."""
    imu = ImuConfig.datasheet() if scenario.imu.preset == "datasheet" else ImuConfig.noiseless()
    noise = {name: getattr(imu, name) * scenario.imu.noise_scale for name in NOISE_TERMS}
    return replace(imu, rate_hz=scenario.imu.rate_hz, gyro_enabled=scenario.imu.gyro, **noise)


class Plant:
    """The world, the leader's motion source and every robot's IMU, as the scenario says.

    Args:
        scenario: what to build (its seed and duration as the run will use them).
        rng: the run's generator; the motion source and then the IMUs draw from it.

    Raises:
        ScenarioError: what the schema cannot check: robots that do not fit the
            arena or overlap, a motion with bad parameters.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        sc = scenario
        robots = sc.expanded_robots()
        self.n = len(robots)
        lead = sc.leader.robot
        where = sc.source or sc.name
        fleet = Fleet([robot_limits(r) for r in robots])
        self.poses0, self.offsets = start_poses(sc)
        obstacles = [
            CircleObstacle(o.x, o.y, o.radius) if o.kind == "circle" else PolygonObstacle(o.vertices)
            for o in sc.world.obstacles
        ]
        try:
            self.world = World(
                sc.world.arena,
                obstacles,
                [RobotBody(r.radius, r.mass) for r in robots],
                self.poses0,
                fleet,
                dt=sc.world.dt,
                substeps=sc.world.substeps,
                friction=sc.world.friction,
            )
        except ValueError as exc:
            raise ScenarioError(f"{where}: world and robots: {exc}") from None
        params = {k: v for k, v in sc.leader.motion.items() if k != "kind"}
        if sc.leader.motion.get("kind") == "pattern":  # the route starts where the leader stands
            params.setdefault("origin", list(self.poses0[lead, :2]))
            params.setdefault("heading", float(self.poses0[lead, 2]))
        try:
            self.motion = make_motion(sc.leader.motion.get("kind", ""), params, rng, sc.world.arena)
        except (ValueError, TypeError) as exc:
            raise ScenarioError(f"{where}: 'leader.motion': {exc}") from None
        self.imu = ImuArray(imu_config(sc), self.n, rng)


def odometry_readout(
    scenario: Scenario, world: World, poses0: NDArray[np.float64], rng: Callable[[], np.random.Generator]
) -> OdometryReadout:
    """What each robot's odometry says (an :class:`~swarm.sim.odometry.OdometryReadout`), as modelled.

    ``rng`` makes the model's generator, and is called only when there is a
    model: the ``perfect`` preset is the truth and draws nothing, so it leaves
    the rest of a run's draws as they were.
    """
    if scenario.odometry.preset == "perfect":
        return OdometryReadout(world)
    config = OdometryConfig.preset(scenario.odometry.preset)
    return OdometryReadout(world, WheelOdometry.for_fleet(world.fleet, config, rng(), poses0))


def range_bearing_sensors(
    scenario: Scenario, world: World, rng: Callable[[], np.random.Generator]
) -> RangeBearingSensors | None:
    """Every robot's range-and-bearing sensor, when its followers close the loop with one (else ``None``).

    ``rng`` makes the sensors' generator, called only when there are sensors.
    """
    if scenario.follower.correction != "range_bearing":
        return None
    return RangeBearingSensors(
        RangeBearingConfig.preset(scenario.range_bearing.preset),
        [r.radius for r in scenario.expanded_robots()],
        Obstacles.from_shapes(world.obstacles),
        scenario.range_bearing.rate_hz,
        scenario.world.dt,
        rng(),
    )
