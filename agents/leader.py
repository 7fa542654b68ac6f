"""The leader's brain: IMU samples → estimator → eight-star encoder → symbols on the bus.

It publishes at most one message per tick, holding every sample taken since
the previous tick, on ``symbols_key(swarm, leader)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from agents.eightstar import StarCodec, StarEncoder, Symbols
from agents.estimator import EstimatorConfig, LeaderEstimator
from agents.messages import SymbolMessage, encode_symbols
from comms.bus import Bus


def symbols_key(swarm: str, leader: int) -> str:
    """The key a leader publishes its symbols on.

    >>> symbols_key("demo", 3)
    'swarm/demo/robot/3/symbols'
    """
    return f"swarm/{swarm}/robot/{leader}/symbols"


class LeaderBrain:
    """Encodes one leader's motion and broadcasts it.

    Args:
        robot: the leader's id.
        codec: the codec every robot of the swarm uses.
        estimator: how IMU samples become navigation-frame accelerations.
        bus: the leader's connection.
        swarm: the swarm's name (part of every key).
        period: the IMU's sample period, seconds.
        t0: when the leader's clock starts.
    """

    def __init__(
        self,
        robot: int,
        codec: StarCodec,
        estimator: EstimatorConfig,
        bus: Bus,
        swarm: str,
        period: float,
        t0: float = 0.0,
    ) -> None:
        if codec.bits is None:
            raise ValueError("a leader needs a codec with quantised magnitudes (bits) to send symbols")
        self.robot = robot
        self.codec = codec
        self.period = period
        self.estimator = LeaderEstimator(estimator, t0)
        self._encoder = StarEncoder(codec)
        self._bus = bus
        self._key = symbols_key(swarm, robot)
        self._pending: list[tuple[float, int, float, int | None]] = []
        self.seq = 0

    def on_imu(self, t: float, accel_body: ArrayLike, gyro_z: float = math.nan) -> None:
        """Take one IMU sample."""
        nav = self.estimator.push(t, accel_body, gyro_z)
        self._pending.append((t, *self._encoder.push(nav)))

    def tick(self) -> SymbolMessage | None:
        """Publish what was sampled since the last tick; return the message sent, if any."""
        if not self._pending:
            return None
        times, directions, magnitudes, levels = zip(*self._pending, strict=True)
        symbols = Symbols(
            np.array(directions, dtype=np.int64), np.array(magnitudes), np.array(levels, dtype=np.int64)
        )
        message = SymbolMessage(self.robot, self.seq, times[0], self.period, symbols)
        self._bus.publish(self._key, encode_symbols(message, self.codec))
        self.seq += 1
        self._pending.clear()
        return message
