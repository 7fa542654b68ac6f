"""One robot's whole brain, the same whether it runs inside the simulator or in its own process.

A :class:`RobotAgent` takes the robot's own sensor readings (its IMU samples and
its pose from odometry) and returns what its wheels should do. The leader
encodes its IMU samples and broadcasts them; a follower rebuilds the leader's
path from what arrives and tracks its slot. The leader's own driving (a route,
a person walking) is not the brain's business: it comes from outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from agents.eightstar import StarCodec
from agents.estimator import EstimatorConfig
from agents.follower import FollowerBrain
from agents.leader import LeaderBrain, symbols_key
from agents.messages import SymbolMessage
from agents.pursuit import PursuitConfig
from comms.bus import Bus


@dataclass(frozen=True)
class AgentConfig:
    """Everything a robot's brain is told before it starts.

    Args:
        robot: its id.
        leader: the id of the robot that leads.
        swarm: the swarm's name (part of every key).
        codec: the codec the swarm agreed on.
        estimator: the leader's estimator settings.
        pursuit: the follower controller, with this robot's limits.
        period: the IMU sample period, seconds.
        start_pose: where it starts, in its own odometry frame.
        offset: its slot in the leader's frame.
        turn_with_leader: whether the slot turns with the leader (see FollowerBrain).
        key: the swarm's key, or None.
        keyframe_every: the leader sends a keyframe after this many samples.
    """

    robot: int
    leader: int
    swarm: str
    codec: StarCodec
    estimator: EstimatorConfig
    pursuit: PursuitConfig
    period: float
    start_pose: tuple[float, float, float]
    offset: tuple[float, float]
    turn_with_leader: bool = True
    key: bytes | None = None
    keyframe_every: int = 10


class RobotAgent:
    """A robot's brain: IMU samples and odometry in, wheel commands and messages out."""

    def __init__(self, config: AgentConfig, bus: Bus) -> None:
        self.config = config
        self.robot = config.robot
        self.bus = bus
        self.leader: LeaderBrain | None = None
        self.follower: FollowerBrain | None = None
        if config.robot == config.leader:
            self.leader = LeaderBrain(
                config.robot,
                config.codec,
                config.estimator,
                bus,
                config.swarm,
                config.period,
                key=config.key,
                keyframe_every=config.keyframe_every,
            )
        else:
            self.follower = FollowerBrain(
                config.robot,
                config.codec,
                bus,
                symbols_key(config.swarm, config.leader),
                config.start_pose,
                config.offset,
                config.pursuit,
                turn_with_leader=config.turn_with_leader,
                key=config.key,
            )

    @property
    def is_leader(self) -> bool:
        """Whether this robot leads."""
        return self.leader is not None

    def on_imu(self, t: float, accel_body: ArrayLike, gyro_z: float = math.nan) -> None:
        """Take one of this robot's IMU samples (only the leader's are used, for now)."""
        if self.leader is not None:
            self.leader.on_imu(t, accel_body, gyro_z)

    def command(self, pose: ArrayLike) -> tuple[float, float] | None:
        """Read the bus and return the wheel command; ``None`` for a leader, which is driven from outside."""
        if self.follower is None:
            return None
        self.follower.receive()
        return self.follower.command(np.asarray(pose, dtype=np.float64))

    def publish(self) -> SymbolMessage | None:
        """Send what the leader sampled this tick; the message sent, if any."""
        return self.leader.tick() if self.leader is not None else None

    def close(self) -> None:
        """Stop listening and close the bus."""
        if self.follower is not None:
            self.follower.close()
        self.bus.close()
