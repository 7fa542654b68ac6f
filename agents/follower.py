"""A follower's brain: symbols off the bus → the leader's path in its own frame → a command.

The follower knows nothing of where the leader is. It assumes only what the
formation says: that it starts in its slot, ``offset`` in the leader's frame,
facing the way the leader faces. So it anchors the reconstructed path at its
own start pose: its slot at time ``t`` is

    start + R(θ_start − ψ₀) · (p_L(t) − p₀ + R(ψ_L(t))·offset − R(ψ₀)·offset)

where ``p_L`` is the leader's displacement reconstructed from the symbols (in
the frame its stream started in), ``ψ_L`` the leader's heading, taken as the
direction of its reconstructed velocity while it moves, and ``p₀``, ``ψ₀``
their values when the follower anchored (zero from the stream's start; a
follower joining a running stream anchors on its next keyframe) (or held at zero when
the formation does not turn with the leader: the follower then replays the
leader's path shifted by its offset, as in the reference paper). This holds wherever
the leader starts, beside, ahead or behind.

Malformed, forged and replayed frames are dropped and counted (``comms.wire.Inbox``);
gaps in the sequence numbers are counted as missed messages, and after one (or
when joining a stream late) the follower takes over the state of the next
keyframe, which is exactly what it would have integrated had it missed nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec
from agents.messages import Keyframe, decode_keyframe, decode_symbols
from agents.pursuit import PursuitConfig, pursuit_command
from agents.reconstruct import VerletStream
from comms.bus import Bus
from comms.wire import Inbox, Kind

MOVING = 0.05
"""m/s: below this the reconstructed leader is taken as standing, its heading kept."""


class FollowerBrain:
    """Reconstructs one leader's path and tracks a slot on it.

    Args:
        robot: this follower's id.
        codec: the swarm's codec.
        bus: this follower's connection.
        leader_key: the key (or pattern) the leader's symbols come on.
        start_pose: ``(x, y, θ)`` where this follower starts, in its own odometry frame.
        offset: its slot in the leader's frame.
        pursuit: controller gains and this robot's limits.
        turn_with_leader: whether the offset turns with the leader's heading (a
            formation) or stays as it was at the start (replaying the path).
        key: the swarm's key; frames without a valid tag are dropped.
        await_keyframe: ignore symbols until a keyframe anchors the stream (a new
            leader that took over mid-motion opens its stream with one).
        term: the term of the leader followed; frames of older terms are dropped.
    """

    def __init__(
        self,
        robot: int,
        codec: StarCodec,
        bus: Bus,
        leader_key: str,
        start_pose: ArrayLike,
        offset: ArrayLike,
        pursuit: PursuitConfig,
        turn_with_leader: bool = True,
        key: bytes | None = None,
        await_keyframe: bool = False,
        term: int = 0,
    ) -> None:
        self.term = term
        self.turn_with_leader = turn_with_leader
        self.inbox = Inbox(key)
        self.robot = robot
        self.codec = codec
        self.start = np.asarray(start_pose, dtype=np.float64)
        self.offset = np.asarray(offset, dtype=np.float64)
        self.pursuit = pursuit
        self._sub = bus.subscribe(leader_key)
        self._stream = VerletStream()
        self._heading = 0.0
        self._heading0 = 0.0  # the leader's heading in its stream's frame when we anchored
        self._base = np.zeros(2)  # the stream's position when we anchored
        self._next_seq: int | None = None
        self.bad_payloads = 0
        self.stale = 0
        self.missed = 0
        self.reanchors = 0
        self._lost = await_keyframe
        self._awaiting = await_keyframe
        self.times: list[float] = []
        self.leader_path: list[NDArray[np.float64]] = []
        self.reference: list[NDArray[np.float64]] = []
        self._slot_velocity = np.zeros(2)

    @property
    def dropped(self) -> int:
        """Messages dropped: malformed, forged, replayed, of an old term, or with a bad payload."""
        return sum(self.inbox.dropped.values()) + self.bad_payloads + self.stale

    def _anchor(self, displacement: NDArray[np.float64]) -> NDArray[np.float64]:
        c, s = math.cos(self.start[2] - self._heading0), math.sin(self.start[2] - self._heading0)
        return self.start[:2] + np.array(
            [c * displacement[0] - s * displacement[1], s * displacement[0] + c * displacement[1]]
        )

    def receive(self) -> int:
        """Drain the bus and extend the reference; return how many samples arrived."""
        arrived = 0
        for message in self._sub.drain():
            frame = self.inbox.accept(message.payload)
            if frame is None:
                continue  # malformed, forged or replayed: counted by the inbox
            if frame.term < self.term:
                self.stale += 1  # a deposed leader's stream
                continue
            try:
                if frame.kind == Kind.KEYFRAME:
                    self._keyframe(decode_keyframe(frame))
                    continue
                decoded = decode_symbols(frame, self.codec)
            except ValueError:
                self.bad_payloads += 1
                continue
            if self._next_seq is None and decoded.seq > 0:
                self._lost = True  # joined late: wait for a keyframe to anchor
            if self._next_seq is not None and decoded.seq > self._next_seq:
                self.missed += decoded.seq - self._next_seq
                self._lost = True
            self._next_seq = decoded.seq + 1
            if self._awaiting:
                continue
            last = self._stream.state()[0]
            for t, accel in zip(decoded.times, self.codec.decode(decoded.symbols), strict=True):
                if last is not None and t <= last:
                    continue  # already covered by a keyframe taken over
                self._add_sample(float(t), accel)
                arrived += 1
        return arrived

    def _keyframe(self, keyframe: Keyframe) -> None:
        """Take over the leader's lossless integrator state if ours went wrong."""
        if not self._lost:
            return
        last = self._stream.state()[0]
        if last is not None and keyframe.t < last:
            return  # older than what we have; the next one will do
        self._stream.restore(keyframe.t, keyframe.position, keyframe.velocity, keyframe.accel)
        if self._awaiting:  # joining: the slot is where we were told it is now, wherever the stream is
            self._base = np.asarray(keyframe.position, dtype=np.float64)
            if self.turn_with_leader and math.hypot(*keyframe.velocity) > MOVING:
                self._heading = self._heading0 = math.atan2(keyframe.velocity[1], keyframe.velocity[0])
        self._lost = self._awaiting = False
        self.reanchors += 1

    def _add_sample(self, t: float, accel: NDArray[np.float64]) -> None:
        position = self._stream.push(t, accel)
        velocity = self._stream.velocity
        if self.turn_with_leader and math.hypot(*velocity) > MOVING:
            self._heading = math.atan2(velocity[1], velocity[0])
        slot = position - self._base + _turn(self.offset, self._heading) - _turn(self.offset, self._heading0)
        world = self._anchor(slot)
        if self.reference:
            dt = t - self.times[-1]
            self._slot_velocity = (world - self.reference[-1]) / dt
        self.times.append(t)
        self.leader_path.append(position)
        self.reference.append(world)

    def command(self, pose: ArrayLike) -> tuple[float, float]:
        """The body twist towards the latest slot; stand still until the first symbol."""
        if not self.reference:
            return 0.0, 0.0
        return pursuit_command(
            np.asarray(pose, dtype=np.float64), self.reference[-1], self._slot_velocity, self.pursuit
        )

    def close(self) -> None:
        """Stop listening."""
        self._sub.close()


def _turn(v: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
