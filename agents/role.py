"""A robot's own leadership: its elector, its handover triggers, and who it should lead or follow.

Every robot decides its role for itself, from what it knows: the roster (the
mission's robots), who is present (the presence tokens its own connection
sees), what its elector hears, its own battery, its own odometry, and the
formation every robot is given (each robot's slot). Nothing outside the robot
tells it to lead or whom to follow.

A leader hands over on its own triggers, once it has led at least
:attr:`HandoverPolicy.min_term_s`:

* ``command``: an operator's order names a successor (``RobotAgent.orders``);
* ``battery``: its own charge fell below ``battery_low``;
* ``goal``: by the formation, another robot's slot is nearer the goal than its
  own by more than ``goal_margin``;
* ``schedule``: it has led ``rotate_every`` seconds.

The successor for ``battery`` and ``schedule`` is the next present robot in id
order (a leader knows no one else's charge; a successor that is low too hands
on after its own minimum term), passing over robots whose presence came back
less than :attr:`HandoverPolicy.settle_s` ago when another will do: a robot
back from a reboot is still catching up with its slot. In a bend it passes over
too the robots whose lead would turn the formation's frame, when one of its own
rank, which heads as it does, is there to take it (the turns are the leader's,
from the arc its own odometry draws and the slots: ``RobotAgent``). A crash needs
no trigger: presence and silence make the others elect a new leader
(:mod:`agents.election`).

Each robot's score for the election (:mod:`agents.leadership_score`) is its own:
its battery, its kind, how near the goal it is measured against how far it
started (no robot knows the others' distances), and, in a bend, how far the
formation's frame would turn if it took the lead (from its leader's stream and
the slots), so that a crashed leader's place goes to a robot in its rank.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from agents.election import LEADER, ElectionConfig, ElectionEvent, ElectionHost, Elector
from agents.leadership_score import TURN_FREE, leadership_score
from comms import checks, keys
from comms.bus import Bus
from comms.wire import Key


@dataclass(frozen=True)
class HandoverPolicy:
    """When a leader hands over, and how it scores itself.

    Args:
        election: the election's settings.
        rotate_every: hand the lead on after this long as leader, s (0: never).
        battery_low: hand it on when its charge falls below this fraction (0: never).
        goal: a point ``[x, y]`` in the robot's odometry frame, or ``None``.
        goal_margin: hand it to a robot nearer the goal than itself by more than this, m.
        min_term_s: lead at least this long before a planned handover (no thrashing), s.
        suitability: how well its kind suits leading (``agents.leadership_score.SUITABILITY``).
        settle_s: a robot whose presence came back this recently is passed over as successor, s.
    """

    election: ElectionConfig = field(default_factory=ElectionConfig)
    rotate_every: float = 0.0
    battery_low: float = 0.0
    goal: tuple[float, float] | None = None
    goal_margin: float = 2.0
    min_term_s: float = 2.0
    suitability: float = 1.0
    settle_s: float = 20.0

    def __post_init__(self) -> None:
        checks.nonnegative("rotate_every", self.rotate_every)
        checks.nonnegative("battery_low", self.battery_low)
        checks.nonnegative("goal_margin", self.goal_margin)
        checks.nonnegative("min_term_s", self.min_term_s)
        checks.nonnegative("settle_s", self.settle_s)


class Role:
    """What one robot's elector decides, and the handovers it starts as leader.

    Args:
        robot: its id.
        bus: its connection (it watches presence and elects on it).
        swarm: the swarm's name.
        policy: when to hand over.
        rng: the generator that times its election (one per robot, from the run's seed).
        key: the swarm's key.
        roster: every robot of the mission (a token for any other id is counted and ignored).
        designated: the robot the mission names to lead first (it scores highest until then).
        start_xy: where the robot started, in its odometry frame (the scale of its goal nearness).
        term, voted_for, quiet: what a restart passes back (see :class:`agents.election.Elector`).
        host: the computer's :class:`agents.election.ElectionHost`, if it hosts the robot with others.
        turn: how far the formation's frame would turn if the robot took the lead now
            (``RobotAgent.turn_if_led``), for its score; none: it never would.
    """

    def __init__(
        self,
        robot: int,
        bus: Bus,
        swarm: str,
        policy: HandoverPolicy,
        rng: np.random.Generator,
        key: Key,
        roster: Collection[int],
        designated: int,
        start_xy: ArrayLike,
        *,
        term: int = 0,
        voted_for: int | None = None,
        quiet: float = 0.0,
        host: ElectionHost | None = None,
        turn: Callable[[], float] | None = None,
    ) -> None:
        self.robot = robot
        self._turn = turn
        self.policy = policy
        self.roster = frozenset(roster)
        self.designated = designated
        self.elector = Elector(
            robot,
            bus,
            swarm,
            policy.election,
            rng,
            key,
            term=term,
            voted_for=voted_for,
            roster=self.roster,
            quiet=quiet,
            host=host,
        )
        if host is not None and policy.goal is None:
            # Its score then reads its battery and the turn its lead would bring (from its stream,
            # which its flock goes on reading), so its host may take its leader's heartbeats for it
            # and score it when it renews (ElectionHost.settle): as it would have scored itself at
            # its last heartbeat, the turn read up to a minimum election timeout later.
            host.scores(robot, self._score_without_goal)
        self._presence = bus.watch(keys.presence(swarm, "*"))
        self._members: set[int] = set()
        self._back_at: dict[int, float] = {}  # when a robot's presence came back after it had gone
        self._gone: set[int] = set()
        self._live: frozenset[int] = frozenset()
        self._unknown_tokens: set[str] = set()
        self.unknown_presence = 0
        self.led_since: float | None = None  # when it took office, while it leads
        self._orders: list[int] = []  # successors operators named while it leads, not yet acted on
        self._pending_until = -math.inf
        start = np.asarray(start_xy, dtype=np.float64)
        self._goal_scale = 1.0
        if policy.goal is not None:
            self._goal_scale = max(float(np.hypot(*(start - np.asarray(policy.goal)))), 1.0)

    @property
    def members(self) -> frozenset[int]:
        """The roster's robots whose presence this robot sees now."""
        return self._live

    def score(self, battery: float, position: ArrayLike) -> float:
        """Its leadership score now, from its own battery and position (odometry frame)."""
        nearness = 0.0
        goal = self.policy.goal
        if goal is not None:
            d = math.hypot(float(position[0]) - goal[0], float(position[1]) - goal[1])
            nearness = max(0.0, 1.0 - d / self._goal_scale)
        elif self.elector.term == 0 and self.robot == self.designated:
            nearness = 1.0
        turn = 0.0 if self._turn is None else self._turn()
        return leadership_score(battery, nearness, self.policy.suitability, turn)

    def _score_without_goal(self, battery: float) -> float:
        """Its score with no goal: from its battery (and its term, for the designated leader, and
        the turn its robot reads now)."""
        return self.score(battery, ())

    def tick(self, t: float, battery: float, position: ArrayLike) -> list[ElectionEvent]:
        """Read presence and the election's traffic, fire its timers; what the elector did."""
        changed = False
        for token, present in self._presence.drain():
            robot = keys.presence_robot(token)
            if robot is not None and robot in self.roster:
                (self._members.add if present else self._members.discard)(robot)
                if not present:
                    self._gone.add(robot)
                elif robot in self._gone:
                    self._back_at[robot] = t
                changed = True
            elif present:  # anyone can declare a token: an id that is no robot of the mission is ignored
                if token not in self._unknown_tokens:
                    self._unknown_tokens.add(token)
                    self.unknown_presence += 1
            else:
                self._unknown_tokens.discard(token)
        if changed:
            self._live = frozenset(self._members)  # one object while it does not change (Elector.tick)
        events = self.elector.tick(t, self._live, self.score(battery, position))
        if self.elector.role == LEADER:
            if self.led_since is None:
                self.led_since = t
        else:
            self.led_since = None
            self._orders.clear()  # orders are for the robot that leads
        return events

    def plan(
        self,
        t: float,
        battery: float,
        ordered: list[int],
        goal_distances: dict[int, float] | None,
        turns: Callable[[], dict[int, float]] | None = None,
    ) -> list[ElectionEvent]:
        """As leader: hand over if a trigger says so (see the module docstring); what the elector did.

        Args:
            ordered: the successors operators named since the last call (kept
                until the leader may hand over).
            goal_distances: each present robot's distance to the goal as the
                formation places it (``None`` without a goal).
            turns: gives, when a successor is chosen, rad for each other robot: how far the
                formation's frame would turn if it led now (``RobotAgent``'s, from its own arc);
                ``None``: not known.
        """
        p = self.policy
        self._orders += ordered
        if self.led_since is None or t < self._pending_until or t - self.led_since < p.min_term_s:
            return []
        others = sorted(self._live - {self.robot})
        if not others:
            return []
        successor, reason = None, ""
        named = [r for r in self._orders if r in others]
        if named:
            successor, reason = named[0], "command"
        elif p.battery_low and battery < p.battery_low:
            successor, reason = self._next(t, others, turns), "battery"
        elif goal_distances is not None and (nearer := self._nearer_goal(goal_distances)) is not None:
            successor, reason = nearer, "goal"
        elif p.rotate_every and t - self.led_since >= p.rotate_every:
            successor, reason = self._next(t, others, turns), "schedule"
        if successor is None:
            return []
        self._orders.clear()
        e = p.election
        self._pending_until = t + e.transfer_timeout + e.election_timeout[1] + 1.0
        return self.elector.transfer(t, successor, reason)

    def settled(self, t: float) -> bool:
        """Whether every robot of the roster is present, none back from a reboot within
        :attr:`HandoverPolicy.settle_s` (such a robot is still finding its slot, its own pose
        restarted from its raw odometry)."""
        if self._live | {self.robot} != self.roster:
            return False
        return all(t - self._back_at.get(i, -math.inf) >= self.policy.settle_s for i in self.roster)

    def defer(self, ordered: list[int]) -> None:
        """As leader: no handover now (its formation is re-forming), but keep the operators' orders."""
        self._orders += ordered

    def _next(self, t: float, others: list[int], turns: Callable[[], dict[int, float]] | None = None) -> int:
        """The next present robot after this one, in id order (round robin), settled ones first,
        and of those, in a bend, one whose lead would not turn the formation's frame (``turns``
        within :data:`agents.leadership_score.TURN_FREE`: a robot of this one's rank) if any."""
        settled = [i for i in others if t - self._back_at.get(i, -math.inf) >= self.policy.settle_s]
        candidates = settled or others
        if turns is not None:
            turn = turns()
            candidates = [i for i in candidates if abs(turn.get(i, math.inf)) <= TURN_FREE] or candidates
        return min(candidates, key=lambda i: (i - self.robot) % (max(self.roster) + 1))

    def _nearer_goal(self, distances: dict[int, float]) -> int | None:
        candidates = [r for r in distances if r != self.robot and r in self._live]
        if not candidates or self.robot not in distances:
            return None
        best = min(candidates, key=lambda r: (distances[r], r))
        return best if distances[best] < distances[self.robot] - self.policy.goal_margin else None

    def close(self) -> None:
        """Stop electing (the bus is the robot's)."""
        self.elector.close()
