"""One robot's part in front handovers: as leader it re-forms the formation and broadcasts the plan,
as follower it takes the plan of the leader it follows.

The maths of the plan and its wire format are :mod:`agents.reassign`'s; this is
the state a robot keeps for it and the messages it sends and reads, so that its
brain (:class:`agents.robot.RobotAgent`) only says when it leads and whom it
follows.
"""

from __future__ import annotations

import math
import secrets
from collections import Counter
from collections.abc import Sequence

import numpy as np

from agents.election import ElectionEvent
from agents.reassign import PLAN_EVERY_S, SlotPlan, decode_plan, encode_plan, front_plan
from comms import keys
from comms.bus import Bus
from comms.wire import Inbox, Key


class FrontHandover:
    """A robot's plans of the formation's slots with ``formation.handover = "front"``.

    Args:
        robot: its id.
        bus: its connection.
        swarm: the swarm's name.
        slots: every robot's slot by id (mission data; the first leader's is the front).
        front: the robot whose slot is the front (the mission's first leader).
        key: the swarm's key.
    """

    def __init__(
        self, robot: int, bus: Bus, swarm: str, slots: Sequence[Sequence[float]], front: int, key: Key
    ) -> None:
        self.robot, self.bus, self.swarm, self.key = robot, bus, swarm, key
        self.slots = np.asarray(slots, dtype=np.float64)
        self.front = front
        self.plan = SlotPlan.fixed(self.slots)
        """Where every robot's slot is, and where it moves to (the plan being followed)."""
        self._reform_at: float | None = None  # as a new leader: when to try re-forming next
        self._sent = -math.inf
        self._seq = 0
        self._epoch = secrets.randbits(32)  # its plans' stream: a reboot starts a new one
        self._plans = bus.subscribe(keys.formation(swarm, "*"))
        self._inbox = Inbox(key, keys.sender)
        self._dropped: Counter[str] = Counter()

    def moving(self, t: float) -> bool:
        """Whether the slots are moving at ``t`` (a re-forming under way)."""
        return t < self.plan.start + self.plan.duration

    def took_lead(self, t: float) -> None:
        """It leads from ``t``: it re-forms the formation around itself as soon as it can."""
        self._reform_at = t

    def lead(self, t: float, term: int, everyone: bool, settled: bool) -> list[ElectionEvent]:
        """One cycle as leader in ``term``: re-form if it is time, broadcast the plan; its events.

        ``everyone``: every robot of the mission is present; ``settled``: and
        none is back from a reboot too recently (:meth:`agents.role.Role.settled`).
        A new leader re-forms the formation around itself once the slots stand
        still and everyone is settled, retrying every :data:`PLAN_EVERY_S`
        while no layout keeps the paths clear (:func:`agents.reassign.front_plan`).
        A robot that goes away (crashes) while the slots move stands where it
        stopped, in someone's way, and a new leader whose own slot moves would
        turn the formation's heading (read from its motion): in both cases
        every slot stops where it is, and the formation re-forms later.
        """
        self._plans.drain()  # a leader takes no one's plan (its own come back to it too)
        events = self._reform(t, term, everyone, settled)
        if t - self._sent >= PLAN_EVERY_S:  # again and again: a robot may have missed it
            frame = encode_plan(self.plan, self.robot, term, self._seq, t, self.key, self._epoch)
            self.bus.publish(keys.formation(self.swarm, self.robot), frame)
            self._seq += 1
            self._sent = t
        return events

    def _reform(self, t: float, term: int, everyone: bool, settled: bool) -> list[ElectionEvent]:
        plan = self.plan
        moving = self.moving(t)
        if moving and (not everyone or self._reform_at is not None):  # stop: away, or a new leader's slot
            here = plan.offsets(t).copy()
            new = SlotPlan(here, here, float(t), 0.0)
            self._reform_at = t + PLAN_EVERY_S
        elif self._reform_at is None or t < self._reform_at or moving:
            return []
        elif not settled:
            self._reform_at = t + PLAN_EVERY_S
            return []
        else:
            new = front_plan(plan, self.slots, self.front, self.robot, t)
            if new is None:
                self._reform_at = t + PLAN_EVERY_S
                return []
            self._reform_at = None
            if np.array_equal(new.to, new.frm):  # already in front, everyone in place
                return []
        self.plan, self._sent = new, -math.inf
        details = {"from": new.frm.tolist(), "to": new.to.tolist(), "start": new.start}
        details["duration"] = new.duration
        return [ElectionEvent(t, "formation", term, self.robot, details)]

    def follow(self, leader: int | None, term: int) -> SlotPlan | None:
        """One cycle as follower of ``leader`` in ``term``: the plan it now takes, if a new one came.

        A plan from anyone else, or of an older term, is not for it (counted as
        ``stale_plan``); one that no leader could have made is dropped as
        ``bad_payload`` (and malformed, forged or replayed frames by its inbox).
        """
        self._reform_at = None
        adopted = None
        for message in self._plans.drain():
            frame = self._inbox.accept(message.payload, message.key)
            if frame is None:
                continue
            if frame.sender != leader or frame.term < term:
                self._dropped["stale_plan"] += 1
                continue
            try:
                plan = decode_plan(frame, self.slots)
            except ValueError:
                self._dropped["bad_payload"] += 1
                continue
            if not plan.same(self.plan):
                self.plan = adopted = plan
        return adopted

    def dropped_by_reason(self) -> Counter[str]:
        """What it dropped, by reason: its inbox's, ``stale_plan`` and ``bad_payload``."""
        return self._dropped + self._inbox.dropped
