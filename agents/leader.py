"""The leader's brain: IMU samples → estimator → eight-star encoder → symbols on the bus.

It publishes at most one ``SYMBOLS`` frame per tick, holding every sample
taken since the previous tick, on ``symbols_key(swarm, leader)``, and every
``keyframe_every`` samples a ``KEYFRAME`` on the same key: the exact state a
follower that missed nothing has integrated, so one that lost symbols or joined
late can take it over. A leader that takes over mid-motion sends one every tick
for its first :data:`OPENING_S` seconds: its followers subscribe only once they
hear it leads, and each should start from the stream's state at once rather
than wait for the next periodic keyframe.
"""

from __future__ import annotations

import math
import secrets

import numpy as np
from numpy.typing import ArrayLike

from agents.eightstar import StarCodec, StarEncoder, Symbols
from agents.estimator import EstimatorConfig, LeaderEstimator
from agents.messages import Keyframe, SymbolMessage, encode_keyframe, encode_symbols
from agents.reconstruct import VerletStream
from comms import keys
from comms.bus import Bus
from comms.wire import Key

TRACK_GAINS = (0.1, 0.5)
"""(1/s², 1/s): how hard the encoded stream is steered onto the estimate's path: a spring of
about three seconds, damped (ζ ≈ 0.8). Gentle on purpose: the codec's own error feedback
already holds the velocity, and a stiffer loop makes the stream's direction wobble, which
followers far from the leader feel as their slots swinging."""

OPENING_S = 0.3
"""Seconds of keyframes on every tick at the start of a stream that takes over mid-motion."""


def symbols_key(swarm: str, leader: int) -> str:
    """The key a leader publishes its symbols and keyframes on (``comms.keys.symbols``).

    >>> symbols_key("demo", 3)
    'swarm/demo/robot/3/symbols'
    """
    return keys.symbols(swarm, leader)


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
        key: the swarm's key, to tag every frame (``None``: untagged; a
            ``comms.wire.RunKey``: tagged, and stamped with the run).
        term: the leadership term this leader serves (carried by every frame).
        keyframe_every: send a keyframe after every this many samples (0: never).
    """

    def __init__(
        self,
        robot: int,
        codec: StarCodec,
        estimator: EstimatorConfig | LeaderEstimator,
        bus: Bus,
        swarm: str,
        period: float,
        t0: float = 0.0,
        key: Key = None,
        term: int = 0,
        keyframe_every: int = 10,
    ) -> None:
        if codec.bits is None:
            raise ValueError("a leader needs a codec with quantised magnitudes (bits) to send symbols")
        self.robot = robot
        self.codec = codec
        self.period = period
        self.estimator = (
            estimator if isinstance(estimator, LeaderEstimator) else LeaderEstimator(estimator, t0)
        )
        self._encoder = StarEncoder(codec)
        self._bus = bus
        self._topic = symbols_key(swarm, robot)
        self.key = key
        self.epoch = secrets.randbits(32)
        """This stream's epoch (``comms.wire``): every stint as leader opens a new stream."""
        self.term = term
        self._pending: list[tuple[float, int, float, int | None]] = []
        self.seq = 0
        self.keyframe_every = keyframe_every
        self._mirror = VerletStream()  # what a follower that missed nothing has integrated
        self._samples = 0
        self._keyframe_seq = 0
        self._periodic = 0  # keyframes due by the sample count so far (one every keyframe_every)
        self._keyframe_now = False
        self._opening_until = -math.inf  # a taken-over stream sends keyframes every tick until then

    def take_over(
        self,
        position: ArrayLike = (0.0, 0.0),
        heading: float = 0.0,
        velocity_body: ArrayLike | None = None,
        t: float | None = None,
        odometry_pose: ArrayLike | None = None,
    ) -> None:
        """Start this leader's stream mid-motion: from where it is, at the speed it has.

        The estimator (which has run since the robot stood still at the start)
        is put at the robot's pose in the formation's stream coordinates
        (``position``, ``heading``: :meth:`agents.robot.RobotAgent.stream_pose`);
        the first tick sends a keyframe with that state, so followers go on
        from it in the same coordinates.

        Args:
            velocity_body: the robot's velocity from its wheel odometry, in its
                body frame, if it has odometry (see :meth:`LeaderEstimator.rebase`).
            t: when the odometry was read (default: the last IMU sample).
            odometry_pose: the odometry's own reading then (for the ``odometry`` estimator).
        """
        t, velocity, accel = self.estimator.rebase(position, heading, velocity_body, t, odometry_pose)
        if t is not None:
            self._mirror.restore(t, self.estimator.position, velocity, accel)
            self._opening_until = t + OPENING_S
        self._keyframe_now = True

    def on_imu(self, t: float, accel_body: ArrayLike, gyro_z: float = math.nan) -> None:
        """Take one IMU sample.

        What is encoded is the estimate's acceleration plus a correction that
        steers the stream the followers rebuild (the mirror) onto the estimate's
        own path: the codec's error feedback keeps the integrated *velocity*
        within a quantum, but a velocity error that small still walks the
        position off by centimetres a second. The correction is a spring and
        damper on the mirror's position and velocity errors (:data:`TRACK_GAINS`);
        the symbols stay the eight-star ones.
        """
        nav = self.estimator.push(t, accel_body, gyro_z)
        m_t, m_p, m_v, m_a = self._mirror.state()
        if m_t is not None and t > m_t:
            h = t - m_t
            e_p, e_v = self.estimator.target()
            kp, kd = TRACK_GAINS
            predicted_p = m_p + h * (m_v + 0.5 * h * m_a)
            predicted_v = m_v + 0.5 * h * (m_a + nav)
            nav = nav + kp * (e_p - predicted_p) + kd * (e_v - predicted_v)
        direction, magnitude, level = self._encoder.push(nav)
        self._mirror.push(t, magnitude * self.codec.basis[direction])
        self._samples += 1
        self._pending.append((t, direction, magnitude, level))

    def tick(self) -> SymbolMessage | None:
        """Publish what was sampled since the last tick; return the symbols sent, if any."""
        message = None
        if self._pending:
            times, directions, magnitudes, levels = zip(*self._pending, strict=True)
            symbols = Symbols(
                np.array(directions, dtype=np.int64), np.array(magnitudes), np.array(levels, dtype=np.int64)
            )
            message = SymbolMessage(self.robot, self.term, self.seq, times[0], self.period, symbols)
            self._bus.publish(self._topic, encode_symbols(message, self.codec, self.key, self.epoch))
            self.seq += 1
            self._pending.clear()
        periodic = self._samples // self.keyframe_every if self.keyframe_every else 0
        due = periodic > self._periodic
        opening = self._mirror.t is not None and self._mirror.t < self._opening_until
        if (due or self._keyframe_now or opening) and self._mirror.t is not None:
            self._periodic = periodic
            self._keyframe_seq += 1
            t, position, velocity, accel = self._mirror.state()
            keyframe = Keyframe(
                self.robot, self.term, self._keyframe_seq, t, tuple(position), tuple(velocity), tuple(accel)
            )
            self._bus.publish(self._topic, encode_keyframe(keyframe, self.key, self.epoch))
            self._keyframe_now = False
        return message
