"""A follower's brain: symbols off the bus → the leader's path in its own frame → a command.

The maths lives in :mod:`agents.flock` (a follower is a flock of one); this is
the single robot's view of it. The follower knows nothing of where the leader
is. It assumes only what the formation says: that it starts in its slot
``o`` in the formation's frame, facing the formation's way. That fixes, once,
how the formation's stream coordinates sit in its own odometry frame, and its
slot at time ``t`` is

    start + R(θ_start) · (P_L(t) − o + R(ψ_L(t))·(o − o_L))

where ``P_L`` is the position of the leader followed (slot ``o_L``) in stream
coordinates, reconstructed from the symbols, and ``ψ_L`` its heading, the
tangent of the reconstructed path where the leader is (:mod:`agents.path_heading`),
turned by what the follower sees of the leader's track when it closes its loop
(:mod:`agents.sighted_turn`); or held at zero
when the formation does not turn with the leader: the follower then replays
the leader's path shifted by its offset, as in the reference paper. This holds
wherever the leader starts, beside, ahead or behind, and through handovers: a
new leader streams in the same coordinates, so a follower only changes ``o_L``.

Malformed, forged and replayed frames are dropped and counted (``comms.wire.Inbox``);
gaps in the sequence numbers are counted as missed messages, and after one (or
when joining a stream late) the follower takes over the state of the next
keyframe, which is exactly what it would have integrated had it missed nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.eightstar import StarCodec
from agents.flock import MOVING, FollowerFlock
from agents.pursuit import PursuitConfig
from agents.sightings import Sightings
from comms.bus import Bus

__all__ = ["MOVING", "FollowerBrain"]


class FollowerBrain(FollowerFlock):
    """Reconstructs one leader's path and tracks a slot on it: a :class:`FollowerFlock` of one.

    Args:
        robot: this follower's id.
        codec: the swarm's codec.
        bus: this follower's connection.
        leader_key: the key (or pattern) the leader's symbols come on.
        start_pose: ``(x, y, θ)`` where this follower started, in its own odometry frame.
        offset: its slot in the formation's frame.
        pursuit: controller gains and this robot's limits.
        turn_with_leader: whether the offset turns with the leader's heading (a
            formation) or stays as it was at the start (replaying the path).
        key: the swarm's key; frames without a valid tag are dropped.
        await_keyframe: ignore symbols until a keyframe anchors the stream (a new
            leader that took over mid-motion opens its stream with one).
        term: the term of the leader followed; frames of older terms are dropped.
        leader_slot: the followed leader's slot in the formation's frame.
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
        leader_slot: ArrayLike = (0.0, 0.0),
    ) -> None:
        super().__init__(
            [robot],
            codec,
            bus,
            leader_key,
            [start_pose],
            [offset],
            [pursuit],
            turn_with_leader=turn_with_leader,
            key=key,
            await_keyframe=await_keyframe,
            term=term,
            leader_slot=leader_slot,
        )
        self.robot = robot
        self.row = 0  # its row of the flock it is (as a hosted robot's seat has a row of its flock)

    @property
    def flock(self) -> FollowerFlock:
        """The flock whose row is this follower: itself."""
        return self

    @property
    def reference(self) -> list[NDArray[np.float64]]:
        """This follower's slot at every sample received, ``(2,)`` each, in its odometry frame."""
        return [slot[0] for slot in self.slots]

    def see_robots(self, sightings: Sightings) -> NDArray[np.float64]:
        """This robot's range-and-bearing readings of a cycle (:meth:`FollowerFlock.queue_readings`),
        taken at once: its own flock of one, in the pass a host runs for many
        (:meth:`FollowerFlock.flush`). Returns ``(2,)``, its slot's correction as they left it."""
        correction = self.queue_readings(0, sightings)
        self.flush()
        return correction

    def command(self, pose: ArrayLike) -> tuple[float, float]:
        """The body twist towards the latest slot; stand still until the first symbol."""
        v, omega = self.commands(np.asarray(pose, dtype=np.float64)[None])
        return float(v[0]), float(omega[0])
