"""Who leads: Raft's leader election (with PreVote and leadership transfer), without the log.

The swarm needs one leader at a time and a new one soon after the old one
dies. Raft's election gives both with messages alone: terms only grow, every
robot votes at most once per term, and a candidate needs a majority, so two
majorities of the same membership always share a voter and **no term ever
has two leaders**. There is no log to replicate, so Raft's "up-to-date" check
is replaced by a *leadership score* the caller computes (battery, distance to
the goal, audibility, kinematics; higher is better, in [0, 1]): a voter
refuses a candidate whose score is below its own by more than a margin, and a
high score shortens the election timeout, so the best-placed robot tends to
time out, and win, first.

**PreVote** (Raft thesis §9.6): before raising its term a robot asks whether
it *could* win; a voter says yes only if it has not heard from a current
leader within the minimum election timeout. A robot cut off by a partition
therefore keeps its term while it is alone and cannot depose a healthy leader
when it returns. Voters are also *sticky*: a follower that heard its leader
within the minimum timeout ignores a real vote request from a higher term
(unless a leadership transfer forced it), and one that knows its term's leader
votes for no one else in that term (etcd's rule). A candidate repeats its
request every heartbeat period until its round is decided, so a lost request
or answer costs a period rather than a whole timeout.

**Transfer** (Raft's TimeoutNow): the leader names a successor, which starts
an election at once in the next term, skipping PreVote and stickiness; the old
leader steps down on seeing the higher term. If no new leader appears within
the transfer timeout the transfer fails and the old leader steps down anyway,
so a normal election follows (the successor ignores a transfer older than the
timeout, so a slow one that wakes up late does not disrupt it).

**Membership.** The quorum is a majority of the *roster*: every robot known
to belong to the swarm, itself included. The roster is what the caller
passes at construction (``roster=``: the robots the scenario lists), grows
from the sender of every authentic frame and from the roster every such frame
carries, and never shrinks. A robot that crashes leaves the presence
membership, not the roster: majorities of two memberships that differ by more
than one robot need not intersect, and a quorum that shrank as robots left let
a partitioned minority elect a second leader in a term whose voters had since
crashed (the stress test found it). So, as in Raft, a majority of the swarm
must be alive and connected for an election to succeed, and robots should
join one at a time: rosters differ only while news of a newcomer spreads, and
majorities of two rosters one robot apart still intersect. A voter refuses a
candidate whose roster lacks robots the voter knows (its count would be too
easy); the answer carries the voter's roster, so the candidate knows better on
its next try.

**Presence is not membership.** The membership the caller passes each tick
comes from presence (Zenoh liveliness tokens), which anyone on the network can
declare. With a key it therefore adds no one to the roster: ten made-up tokens
would otherwise make a majority of three robots impossible. An id presence
names outside the roster is ignored and counted (``unknown_presence``);
presence only says that a known robot has *left*, and a robot that left is
taken as present again once it is heard in an authentic frame. Without a key
nothing is authentic, and presence joins the roster as frames do (a forger
can then add made-up robots: that costs availability, never safety). A
heartbeat from a robot outside the presence membership holds no lease, and
when the followed leader leaves it the election timer is shortened
(``fast_failover``), since presence already says what silence would take a
timeout to prove. With ``quorum`` off a candidate needs a majority only of the
robots it can reach (that answered its round, or were heard lately): a robot
that hears nobody leads alone, at the price of safety (two sides of a
partition each elect a leader, possibly in the same term).

**Restarts.** Raft keeps ``term`` and ``voted_for`` on stable storage; pass
them back (``term=``, ``voted_for=``, from :attr:`Elector.saved`), with the
roster (``roster=``), to a restarted robot. A
robot that lost them must not vote again in a term it may already have voted
in: give it ``quiet=`` seconds (two maximum election timeouts is plenty)
during which it follows leaders, adopts terms and learns the roster but
neither votes nor campaigns.

One subscription, ``swarm/<swarm>/robot/*/election/**``, carries everything;
every key names its sender, so ``comms.faults.robot_from_key`` finds it for
partitions, and answers meant for other robots are dropped by key before
they are decoded::

    swarm/<swarm>/robot/<sender>/election           heartbeats, pre-vote and vote requests
    swarm/<swarm>/robot/<sender>/election/<target>  pre-vote and vote answers, transfers

Every message is a ``comms.wire`` frame whose header term is: the leader's
term (``HEARTBEAT``, ``TRANSFER``), the term the candidate asks for
(``PREVOTE_REQUEST``: its term + 1, which no one adopts; ``VOTE_REQUEST``), the
term asked for (``PREVOTE``) or the voter's term (``VOTE``). Payloads,
big-endian, each followed by the sender's roster (``u16 n``, then ``n`` ×
``u16`` robot ids, ascending)::

    HEARTBEAT        f32 leader's score
    PREVOTE_REQUEST  f32 candidate's score, u8 flags (bit 0: forced by a transfer)
    VOTE_REQUEST     f32 candidate's score, u8 flags
    PREVOTE, VOTE    u16 candidate, u32 voter's term, u8 granted (0 or 1)
    TRANSFER         u16 successor

Sequence numbers follow the clock (``max(last + 1, ⌊1000·t⌋)``); they fit 32
bits for 49 days of clock. Each elector draws a random epoch (``comms.wire``),
so a robot that restarts without its state opens a new stream the others'
replay guards accept, and retire the old one.

Everything dropped is counted in ``elector.inbox.dropped`` by reason: the
wire's (``malformed``, ``unauthenticated``, ``forged``, ``replayed``,
``stale_term``, ``wrong_sender``: a frame whose header names another sender
than its key), ``bad_payload``, ``wrong_kind`` and ``unknown_presence``.
"""

from __future__ import annotations

import math
import secrets
import struct
from collections import Counter
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from comms import checks, keys
from comms.bus import Bus
from comms.wire import Frame, Inbox, Key, Kind, authenticated, encode

FOLLOWER = "follower"
CANDIDATE = "candidate"
LEADER = "leader"

HEARTBEAT = struct.Struct(">f")
REQUEST = struct.Struct(">fB")
ANSWER = struct.Struct(">HIB")
TRANSFER = struct.Struct(">H")
COUNT = struct.Struct(">H")
FORCED = 0x01

EVENT_KINDS = frozenset(
    {
        "term",  # this robot entered a new term (details: reason, source)
        "prevote",  # it started a pre-election for term + 1
        "prevote_rejected",  # it refused a pre-vote (details: candidate, why)
        "vote",  # it granted its vote (details: candidate)
        "vote_rejected",  # it refused a vote (details: candidate, why)
        "leader",  # it took office (details: votes, roster size)
        "step_down",  # it stopped leading (details: reason)
        "transfer",  # it, the leader, handed over (details: successor, reason)
        "transfer_failed",  # no new leader within the transfer timeout (details: successor)
        "formation",  # a new leader re-formed the formation around it (details: its plan, agents.reassign)
    }
)
_EPS = 1e-9


def election_key(swarm: str, robot: int) -> str:
    """Where ``robot`` broadcasts heartbeats and requests (``comms.keys.election``)."""
    return keys.election(swarm, robot)


def direct_key(swarm: str, sender: int, target: int) -> str:
    """Where ``sender`` sends an answer or a transfer meant for ``target`` alone."""
    return keys.election(swarm, sender, target)


def election_pattern(swarm: str) -> str:
    """The one pattern every elector subscribes to; answers for others are dropped by key."""
    return keys.election_pattern(swarm)


@dataclass(frozen=True)
class ElectionConfig:
    """How the election behaves; the defaults suit a 100 Hz simulation on a good radio.

    Args:
        heartbeat: the leader's heartbeat period, seconds.
        election_timeout: (min, max) of the randomised election timeout,
            seconds, redrawn every time the timer restarts. Randomness spreads
            the candidates so one usually asks before the others do; the
            minimum must exceed the heartbeat period, or followers would time
            out between heartbeats.
        prevote: run a pre-election before raising the term (Raft §9.6).
        quorum: a candidate needs a majority of the roster; off, only of the
            robots it can reach (available, not safe).
        transfer_timeout: how long a leader waits for its successor to take
            office before it gives up and steps down, seconds.
        score_margin: a voter refuses a candidate whose score is below its own
            by more than this.
        score_weight: the share of the timeout range the score decides (0: the
            score does not shorten the timeout; 1: the timeout is set by the
            score alone, no randomness). With ``w`` the timeout is
            ``min + (max - min)·((1 - w)·u + w·(1 - score))``, ``u`` uniform.
        fast_failover: when the leader a follower follows leaves the
            presence membership, restart its timer without the minimum timeout (the
            randomised, score-weighted part only), since presence already
            says what silence would take a timeout to prove.
    """

    heartbeat: float = 0.1
    election_timeout: tuple[float, float] = (0.5, 1.0)
    prevote: bool = True
    quorum: bool = True
    transfer_timeout: float = 0.5
    score_margin: float = 0.1
    score_weight: float = 0.7
    fast_failover: bool = True

    def __post_init__(self) -> None:
        checks.positive("ElectionConfig.heartbeat", self.heartbeat)
        checks.positive("ElectionConfig.transfer_timeout", self.transfer_timeout)
        try:
            lo, hi = (float(x) for x in self.election_timeout)
        except (TypeError, ValueError):
            raise ValueError(
                f"ElectionConfig.election_timeout must be (min, max) seconds, got {self.election_timeout!r}"
            ) from None
        if not self.heartbeat < lo <= hi < math.inf:
            raise ValueError(
                f"ElectionConfig.election_timeout must satisfy heartbeat ({self.heartbeat}) < min <= max, "
                f"got {self.election_timeout!r}"
            )
        object.__setattr__(self, "election_timeout", (lo, hi))
        if not 0.0 <= self.score_margin < math.inf:
            raise ValueError(f"ElectionConfig.score_margin must be >= 0, got {self.score_margin!r}")
        if not 0.0 <= self.score_weight <= 1.0:
            raise ValueError(f"ElectionConfig.score_weight must be in [0, 1], got {self.score_weight!r}")
        for name in ("prevote", "quorum", "fast_failover"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ElectionConfig.{name} must be a bool, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class ElectionEvent:
    """Something an elector did, for the run's event log.

    Attributes:
        t: when, seconds.
        kind: one of :data:`EVENT_KINDS`.
        term: the robot's term after the event.
        robot: the robot that did it.
        details: kind-specific, JSON-ready values.
    """

    t: float
    kind: str
    term: int
    robot: int
    details: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"unknown election event kind {self.kind!r}")

    def as_dict(self) -> dict:
        """One JSON line's worth: ``t``, ``kind``, ``term``, ``robot``, then the details.

        >>> ElectionEvent(1.5, "leader", 3, 2, {"votes": 3}).as_dict()
        {'t': 1.5, 'kind': 'leader', 'term': 3, 'robot': 2, 'votes': 3}
        """
        return {"t": self.t, "kind": self.kind, "term": self.term, "robot": self.robot, **self.details}


def _is_id(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, int) and 0 <= value < 2**16


class Elector:
    """One robot's side of the election; call :meth:`tick` once per simulation tick.

    Args:
        robot: this robot's id.
        bus: its connection; the elector opens one subscription on it.
        swarm: the swarm's name (part of every key).
        config: timing and rules, the same on every robot.
        rng: the source of its randomised timeouts.
        key: the swarm's key (a ``comms.wire.RunKey`` for a run): frames are
            tagged with it, and untagged, forged or foreign ones are dropped.
        term: the term it saved before a restart (0 on first boot).
        voted_for: whom it voted for in ``term``, saved likewise.
        roster: the robots known to belong: the scenario's, or the roster
            it saved before a restart (it learns more from what it hears).
        quiet: seconds after its first tick during which it neither votes nor
            campaigns; for a robot that restarted without its saved state.
        host: the :class:`ElectionHost` of the computer it runs on with others,
            if any: then its frames come decoded from the host's one
            subscription, and it tells the host when its timers next need it
            (:attr:`next_wake`), so the host ticks it only when it has work.
    """

    def __init__(
        self,
        robot: int,
        bus: Bus,
        swarm: str,
        config: ElectionConfig,
        rng: np.random.Generator,
        key: Key = None,
        *,
        term: int = 0,
        voted_for: int | None = None,
        roster: Collection[int] = (),
        quiet: float = 0.0,
        host: ElectionHost | None = None,
    ) -> None:
        if not _is_id(robot):
            raise ValueError(f"robot must be an id in 0..65535, got {robot!r}")
        if not isinstance(config, ElectionConfig):
            raise ValueError(f"config must be an ElectionConfig, got {config!r}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        if isinstance(term, bool) or not isinstance(term, int) or not 0 <= term < 2**32:
            raise ValueError(f"term must be an int in 0..2**32-1, got {term!r}")
        if voted_for is not None and not _is_id(voted_for):
            raise ValueError(f"voted_for must be a robot id or None, got {voted_for!r}")
        roster = frozenset(roster) | {robot}
        if not all(_is_id(r) for r in roster):
            raise ValueError(f"roster must hold robot ids in 0..65535, got {sorted(roster)!r}")
        if not 0.0 <= quiet < math.inf:
            raise ValueError(f"quiet must be >= 0 seconds, got {quiet!r}")
        self.robot = robot
        self.config = config
        self.swarm = swarm
        self._bus = bus
        self._rng = rng
        self._key = key
        self._own_key = election_key(swarm, robot)
        self._direct: dict[int, str] = {}
        self._host = host
        self._sub = bus.subscribe(election_pattern(swarm)) if host is None else None
        self._mine = f"/election/{robot}"
        self.inbox = Inbox(key, keys.sender)  # hosted: only what it drops itself (the host accepts)
        self._epoch = secrets.randbits(32)  # this stream's: not from rng, which times the election
        self._trust_presence = not authenticated(key)
        self._lo, self._hi = config.election_timeout
        self._term = term
        self._voted_for = voted_for
        self._role = FOLLOWER
        self._leader: int | None = None
        self._leader_known = False  # a leader of this term was heard: refuse votes to anyone else
        self._leader_seen = -math.inf
        self._prevoting = False
        self._grants: set[int] = set()
        self._answered: set[int] = set()  # who answered this round, granted or not (for quorum off)
        self._deadline: float | None = None  # None until the first tick
        self._next_heartbeat = math.inf
        self._next_retry = math.inf
        self._forced = False  # the current candidacy was started by a transfer
        self._rejected: tuple[str, int, int] | None = None  # the last rejection reported, not to repeat it
        self._transfer: tuple[int, float, int] | None = None  # successor, deadline, term
        self._quiet = quiet
        self._quiet_until = math.inf
        self._members_seen: object = None
        self._members: frozenset[int] = frozenset()  # the caller's membership, as it passed it
        self._present: frozenset[int] = frozenset()  # who is alive now: known members that have not left
        self._departed: set[int] = set()  # left the membership; present again once heard in a frame
        self._unknown: frozenset[int] = frozenset()  # in the membership, not in the roster
        self._roster: frozenset[int] = frozenset()  # who belongs: the quorum's denominator
        self._roster_tail = b""
        self._grow_roster(roster)
        self._heard: dict[int, float] = {}
        self._seq = 0
        self._t = 0.0
        self._score = 0.0
        self._events: list[ElectionEvent] = []
        self._handlers = {
            Kind.HEARTBEAT: self._on_heartbeat,
            Kind.PREVOTE_REQUEST: self._on_prevote_request,
            Kind.PREVOTE: self._on_prevote,
            Kind.VOTE_REQUEST: self._on_vote_request,
            Kind.VOTE: self._on_vote,
            Kind.TRANSFER: self._on_transfer,
        }
        if host is not None:
            host.join(self)

    # -- what the caller reads -------------------------------------------------------------------

    @property
    def role(self) -> str:
        """``"follower"``, ``"candidate"`` or ``"leader"`` (a pre-candidate is a follower)."""
        return self._role

    @property
    def term(self) -> int:
        """The current term; it never decreases."""
        return self._term

    @property
    def leader(self) -> int | None:
        """The leader this robot follows in its term (itself when leading), or ``None``."""
        return self._leader

    @property
    def voted_for(self) -> int | None:
        """Whom it voted for in its current term."""
        return self._voted_for

    @property
    def prevoting(self) -> bool:
        """Whether a pre-election of its own is under way."""
        return self._prevoting

    @property
    def roster(self) -> frozenset[int]:
        """Every robot known to belong to the swarm (it never shrinks)."""
        return self._roster

    @property
    def next_wake(self) -> float:
        """When its timers next need a tick if no frame arrives and the membership stands still.

        A tick before then, with nothing arrived and the same membership, does
        nothing: so a host need not tick it (``-inf``: every tick, as a
        leader, a robot transferring the lead, or one never ticked yet).
        """
        if self._deadline is None or self._role == LEADER or self._transfer is not None:
            return -math.inf
        if self._prevoting or self._role == CANDIDATE:
            # Its tick retries at t + ε ≥ next_retry; a little early is harmless (the tick looks again).
            return min(self._deadline, self._next_retry - 2 * _EPS)
        return self._deadline

    @property
    def lease_from(self) -> int | None:
        """The leader whose next heartbeat, in this term and with this robot's roster, would do nothing
        but renew its lease and redraw its timer (what :meth:`renew` does); ``None`` if one could do more.

        A follower that knows its term's leader and sees it present, with no pre-election or
        transfer of its own under way: its tick at such a heartbeat emits nothing and sends nothing.
        """
        leader = self._leader
        if (
            leader is None
            or leader == self.robot
            or self._role != FOLLOWER
            or self._prevoting
            or self._transfer is not None
            or self._deadline is None
            or not self._leader_known
            or leader not in self._present
        ):
            return None
        return leader

    @property
    def saved(self) -> tuple[int, int | None]:
        """``(term, voted_for)``: what Raft keeps on stable storage across a restart (and :attr:`roster`)."""
        return self._term, self._voted_for

    # -- what the caller calls -------------------------------------------------------------------

    def tick(self, t: float, members: Collection[int], score: float) -> list[ElectionEvent]:
        """Handle what arrived, fire the timers, send what is due; return what happened.

        Args:
            t: the current time, seconds (non-decreasing).
            members: the robots known to be alive now (this robot need not
                be listed); they also join the roster. Pass the same
                ``frozenset`` while it does not change and the elector does
                not even compare it.
            score: this robot's leadership score now, in [0, 1].
        """
        if not 0.0 <= score <= 1.0:
            raise ValueError(f"score must be in [0, 1], got {score!r}")
        if self._host is not None and self._host.holds(self.robot):
            raise RuntimeError(f"robot {self.robot}: its host took heartbeats for it and did not renew it")
        self._t, self._score = t, score
        self._events = events = []
        if self._deadline is None:
            self._quiet_until = t + self._quiet
            self._reset_timer()
        if members is not self._members_seen or not isinstance(members, frozenset):
            self._update_members(members)
        for frame in self._receive() if self._host is None else self._host.mail(self.robot):
            handler = self._handlers.get(frame.kind)
            if handler is None:
                self.inbox.dropped["wrong_kind"] += 1  # authentic, but not election traffic
                continue
            sender = frame.sender
            self._heard[sender] = t
            if sender not in self._roster:
                self._grow_roster({sender})
            if sender in self._departed and sender in self._members:
                self._departed.discard(sender)  # it left, and it is back: heard, not just announced
                self._refresh_present()
            handler(frame)
        if self._role == LEADER:
            if t + _EPS >= self._next_heartbeat:
                self._send(Kind.HEARTBEAT, self._term, HEARTBEAT.pack(score))
                period = self.config.heartbeat
                while self._next_heartbeat <= t + _EPS:
                    self._next_heartbeat += period
        elif t >= self._deadline:
            self._campaign()
        elif (self._prevoting or self._role == CANDIDATE) and t + _EPS >= self._next_retry:
            if self._won(settled=True):
                self._advance()
            else:
                self._request()  # a lost request or answer costs a heartbeat period, not a whole timeout
        if self._transfer is not None:
            self._check_transfer()
        if self._host is not None:
            leader = self.lease_from
            lease = None if leader is None else (leader, self._term, self._roster_tail)
            self._host.wake_at(self.robot, self.next_wake, lease)
        return events

    def renew(self, t: float, beats: int, score: float) -> None:
        """Its leader's ``beats`` heartbeats, the last at ``t``, that its host took for it while it had
        nothing else to do (:attr:`lease_from`, :meth:`ElectionHost.settle`): what its ticks at them
        would have done. Each renewed its lease and redrew its timer from ``score``, its score then;
        only the last draw counts, the ones before it only advance its generator.
        """
        if beats > 1:
            self._rng.random(beats - 1)  # the same stream as beats - 1 single draws
        self._t, self._score = t, score
        self._heard[self._leader] = t
        self._leader_seen = t
        self._reset_timer()

    def _receive(self) -> list[Frame]:
        """What arrived on its own subscription for it: authentic, new, from another robot."""
        own, mine, accept = self._own_key, self._mine, self.inbox.accept
        frames = []
        for message in self._sub.drain():
            key = message.key
            if key == own or not (key.endswith("/election") or key.endswith(mine)):
                continue  # its own broadcast, or an answer meant for another robot
            frame = accept(message.payload, key)
            if frame is not None and frame.sender != self.robot:
                frames.append(frame)
        return frames

    def transfer(self, t: float, successor: int, reason: str) -> list[ElectionEvent]:
        """Hand leadership to ``successor``: it starts an election in the next term at once.

        Raises:
            RuntimeError: this robot is not the leader, or a transfer is under way.
            ValueError: ``successor`` is this robot.
        """
        if self._role != LEADER:
            raise RuntimeError(f"robot {self.robot} is not the leader, it cannot transfer leadership")
        if self._transfer is not None:
            raise RuntimeError(f"robot {self.robot} is already transferring to {self._transfer[0]}")
        if successor == self.robot:
            raise ValueError("a leader cannot transfer leadership to itself")
        self._t = t
        self._events = events = []
        self._transfer = (successor, t + self.config.transfer_timeout, self._term)
        self._send(Kind.TRANSFER, self._term, TRANSFER.pack(successor), to=successor)
        self._emit("transfer", successor=successor, reason=reason)
        return events

    def step_down(self, t: float, reason: str) -> list[ElectionEvent]:
        """Stop leading, keeping the term, so that the others elect someone else; no-op if not leading."""
        self._t = t
        self._events = events = []
        if self._role == LEADER:
            self._resign(reason)
        return events

    def close(self) -> None:
        """Close the elector's subscription, or leave its host (the bus is the caller's)."""
        if self._host is not None:
            self._host.leave(self)
        else:
            self._sub.close()

    # -- state changes ---------------------------------------------------------------------------

    def _emit(self, kind: str, **details: object) -> None:
        self._events.append(ElectionEvent(self._t, kind, self._term, self.robot, details))

    def _reset_timer(self) -> None:
        w = self.config.score_weight
        frac = (1.0 - w) * self._rng.random() + w * (1.0 - self._score)
        self._deadline = self._t + self._lo + (self._hi - self._lo) * frac

    def _enter_term(self, term: int, reason: str, source: int) -> None:
        was_leader = self._role == LEADER
        self._term = term
        self._voted_for = None
        self._leader = None
        self._leader_known = False
        self._leader_seen = -math.inf
        self._prevoting = False
        self._grants = set()
        self._role = FOLLOWER
        self._next_heartbeat = math.inf
        self._emit("term", reason=reason, source=source)
        if was_leader:
            self._emit("step_down", reason="higher term")
            self._reset_timer()

    def _resign(self, reason: str) -> None:
        self._role = FOLLOWER
        self._leader = None
        self._leader_seen = -math.inf
        self._next_heartbeat = math.inf
        # Time out after every follower would, so that one of them, not this robot, takes over.
        self._deadline = self._t + self._hi + (self._hi - self._lo) * self._rng.random()
        self._emit("step_down", reason=reason)

    def _update_members(self, members: Collection[int]) -> None:
        self._members_seen = members
        current = members if isinstance(members, frozenset) else frozenset(members)
        if current == self._members:
            return
        if not current <= self._roster:
            if not all(_is_id(r) for r in current):
                raise ValueError(f"members must be robot ids in 0..65535, got {sorted(current)!r}")
            if self._trust_presence:  # keyless: a token is worth as much as a frame
                self._grow_roster(current)
        self._departed |= self._members - current
        self._members = current
        new_unknown = len(current - self._roster - self._unknown)
        if new_unknown:
            self.inbox.dropped["unknown_presence"] += new_unknown
        self._refresh_present()
        if self._leader is not None and self._leader != self.robot and self._leader not in self._present:
            self._leader = None  # its lease is void; the term still had a leader, so no vote in it
            self._leader_seen = -math.inf
            if self.config.fast_failover and self._deadline is not None:
                # Presence says the leader is gone: no need to wait a whole timeout for silence to say so.
                before = self._deadline
                self._reset_timer()
                self._deadline = min(before, self._deadline - self._lo)

    def _refresh_present(self) -> None:
        """Who is present: the members presence names that belong to the roster and have not left."""
        members, roster = self._members, self._roster
        self._unknown = members - roster
        known = members if not self._unknown else members & roster
        self._present = known - self._departed if self._departed else known

    def _grow_roster(self, robots: Collection[int]) -> None:
        self._roster = roster = self._roster | frozenset(robots)
        self._roster_tail = COUNT.pack(len(roster)) + struct.pack(f">{len(roster)}H", *sorted(roster))
        if self._unknown:
            self._refresh_present()

    def _won(self, settled: bool = False) -> bool:
        """Whether this round's grants make a majority.

        A majority of the roster always does. Without ``quorum``, once the
        round has had a retry period for its answers (``settled``), so does a
        majority of the robots that can be reached: itself, those that
        answered this round and those heard from within the maximum timeout.
        """
        if len(self._grants & self._roster) > len(self._roster) // 2:
            return True
        if self.config.quorum or not settled:
            return False
        since = self._t - self._hi
        reachable = self._answered | {r for r, t in self._heard.items() if t >= since}
        return len(self._grants) > len(reachable | {self.robot}) // 2

    def _campaign(self) -> None:
        if self._t < self._quiet_until:
            self._reset_timer()
        elif self.config.prevote:
            self._role = FOLLOWER
            self._prevoting = True
            self._grants = {self.robot}
            self._answered = set()
            self._reset_timer()
            self._emit("prevote", proposed=self._term + 1)
            self._request()
            if self._won():
                self._start_election(forced=False)
        else:
            self._start_election(forced=False)

    def _start_election(self, forced: bool) -> None:
        self._enter_term(self._term + 1, "transfer" if forced else "campaign", self.robot)
        self._role = CANDIDATE
        self._voted_for = self.robot
        self._grants = {self.robot}
        self._answered = set()
        self._forced = forced
        self._reset_timer()
        self._request()
        if self._won():
            self._take_office()

    def _advance(self) -> None:
        """This round is won: from pre-election to election, or from election to office."""
        if self._prevoting:
            self._start_election(forced=False)
        else:
            self._take_office()

    def _request(self) -> None:
        """(Re)send this round's request; voters answer a repeat exactly as they did the first time."""
        self._next_retry = self._t + self.config.heartbeat
        if self._prevoting:
            self._send(Kind.PREVOTE_REQUEST, self._term + 1, REQUEST.pack(self._score, 0))
        else:
            flags = FORCED if self._forced else 0
            self._send(Kind.VOTE_REQUEST, self._term, REQUEST.pack(self._score, flags))

    def _take_office(self) -> None:
        self._role = LEADER
        self._leader = self.robot
        self._leader_known = True
        self._prevoting = False
        self._deadline = math.inf
        self._emit("leader", votes=sorted(self._grants), roster=len(self._roster))
        self._send(Kind.HEARTBEAT, self._term, HEARTBEAT.pack(self._score))
        self._next_heartbeat = self._t + self.config.heartbeat

    def _check_transfer(self) -> None:
        successor, deadline, term = self._transfer
        if self._term > term and self._leader is not None:
            self._transfer = None  # someone took office in a later term: handed over
        elif self._t >= deadline:
            self._transfer = None
            self._emit("transfer_failed", successor=successor)
            if self._role == LEADER:
                self._resign("transfer failed")

    # -- messages --------------------------------------------------------------------------------

    def _send(self, kind: Kind, term: int, payload: bytes, to: int | None = None) -> None:
        self._seq = max(self._seq + 1, int(self._t * 1000.0))
        payload += self._roster_tail
        frame = Frame(kind, term, self.robot, self._seq, self._t, payload, epoch=self._epoch)
        data = encode(frame, self._key)
        if to is None:
            key = self._own_key
        else:
            key = self._direct.get(to)
            if key is None:
                key = self._direct[to] = direct_key(self.swarm, self.robot, to)
        self._bus.publish(key, data)

    def _unpack(self, layout: struct.Struct, frame: Frame, scored: bool = False) -> tuple | None:
        """The payload's fields then the size of the sender's roster, which joins this one's.

        ``None`` (counted as ``bad_payload``) if the payload does not fit its kind.
        """
        payload, size = frame.payload, layout.size
        values = None
        if len(payload) >= size + COUNT.size:
            (count,) = COUNT.unpack_from(payload, size)
            if len(payload) == size + COUNT.size + 2 * count:
                values = layout.unpack_from(payload)
        if values is None or (scored and not math.isfinite(values[0])):
            self.inbox.dropped["bad_payload"] += 1
            return None
        if payload[size:] != self._roster_tail:  # the same roster as this one's: nothing to learn
            ids = struct.unpack_from(f">{count}H", payload, size + COUNT.size)
            if not self._roster.issuperset(ids):
                self._grow_roster(ids)
        return (*values, count)

    def _reject(self, kind: str, candidate: int, term: int, why: str) -> None:
        if self._rejected != (kind, candidate, term):  # a retried request is refused, and reported, once
            self._rejected = (kind, candidate, term)
            self._emit(kind, candidate=candidate, why=why)

    def _lease_held(self) -> bool:
        """Whether a current leader was heard within the minimum election timeout (or this is it)."""
        return self._role == LEADER or (self._leader is not None and self._t - self._leader_seen < self._lo)

    def _on_heartbeat(self, frame: Frame) -> None:
        if frame.term < self._term or self._unpack(HEARTBEAT, frame, scored=True) is None:
            return  # a deposed leader; it will hear the current one's heartbeats
        if frame.term > self._term:
            self._enter_term(frame.term, "heartbeat", frame.sender)
        if self._role == LEADER:
            return  # two leaders in one term cannot happen; never yield to one
        self._leader_known = True
        if frame.sender not in self._present:
            return  # late news from a robot presence says is gone: it holds no lease
        self._role = FOLLOWER
        self._prevoting = False
        self._leader = frame.sender
        self._leader_seen = self._t
        self._reset_timer()

    def _on_prevote_request(self, frame: Frame) -> None:
        request = self._unpack(REQUEST, frame, scored=True)
        if request is None:
            return
        why = None
        if self._t < self._quiet_until:
            why = "quiet"
        elif frame.term <= self._term:
            why = "stale term"
        elif self._lease_held():
            why = "leader alive"
        elif request[2] < len(self._roster):
            why = "roster"  # it would count a majority of too few robots
        elif request[0] < self._score - self.config.score_margin:
            why = "score"
        self._send(
            Kind.PREVOTE, frame.term, ANSWER.pack(frame.sender, self._term, why is None), to=frame.sender
        )
        if why is not None:
            self._reject("prevote_rejected", frame.sender, frame.term, why)

    def _on_prevote(self, frame: Frame) -> None:
        answer = self._unpack(ANSWER, frame)
        if answer is None or answer[0] != self.robot:
            return
        _, voter_term, granted, _ = answer
        if self._prevoting and frame.term == self._term + 1:
            self._answered.add(frame.sender)
            if granted:
                self._grants.add(frame.sender)
                if self._won():
                    self._start_election(forced=False)
        if not granted and voter_term > self._term:
            self._enter_term(voter_term, "prevote answer", frame.sender)

    def _on_vote_request(self, frame: Frame) -> None:
        request = self._unpack(REQUEST, frame, scored=True)
        if request is None:
            return
        candidate, forced = frame.sender, bool(request[1] & FORCED)
        if frame.term > self._term:
            if not forced and self._role != LEADER and self._lease_held():
                self._reject("vote_rejected", candidate, frame.term, "leader alive")
                return  # sticky: not even the term is taken
            self._enter_term(frame.term, "vote request", candidate)
        why = None
        if frame.term < self._term:
            why = "stale term"
        elif self._t < self._quiet_until:
            why = "quiet"
        elif self._voted_for != candidate and (self._voted_for is not None or self._leader_known):
            why = "voted" if self._voted_for is not None else "leader known"
        elif request[2] < len(self._roster):
            why = "roster"
        elif not forced and request[0] < self._score - self.config.score_margin:
            why = "score"
        if why is None:
            if self._voted_for != candidate:
                self._voted_for = candidate
                self._emit("vote", candidate=candidate)
            self._reset_timer()
        else:
            self._reject("vote_rejected", candidate, frame.term, why)
        self._send(Kind.VOTE, self._term, ANSWER.pack(candidate, self._term, why is None), to=candidate)

    def _on_vote(self, frame: Frame) -> None:
        answer = self._unpack(ANSWER, frame)
        if answer is None:
            return
        if frame.term > self._term:
            self._enter_term(frame.term, "vote answer", frame.sender)
            return
        if answer[0] == self.robot and self._role == CANDIDATE and frame.term == self._term:
            self._answered.add(frame.sender)
            if answer[2]:
                self._grants.add(frame.sender)
                if self._won():
                    self._take_office()

    def _on_transfer(self, frame: Frame) -> None:
        answer = self._unpack(TRANSFER, frame)
        if answer is None or answer[0] != self.robot or frame.term < self._term:
            return
        if self._t - frame.stamp > self.config.transfer_timeout:
            return  # the old leader has given up on it by now; starting an election would only disrupt
        if frame.term > self._term:
            self._enter_term(frame.term, "transfer", frame.sender)
        if self._role != LEADER and self._t >= self._quiet_until:
            self._start_election(forced=True)


class ElectionHost:
    """The electors of the robots one computer hosts, on one connection: each frame decoded once.

    An elector of its own drains its own subscription and decodes every frame
    (HMAC and all) itself, and its robot ticks it every cycle. Robots hosted
    together (the simulator, a base station) hear the same frames on one
    connection: the host drains it once a cycle (:meth:`collect`), before any
    elector ticks, accepts each frame once (one replay guard serves them all,
    since they all see every sender's frames in the same order), and hands a
    broadcast to every hosted elector but its sender's and an answer to its
    target alone. Each elector, after its tick, tells the host when its timers
    next need it (:attr:`Elector.next_wake`); :meth:`due` is then an array
    compare. Hosted electors elect exactly as they would each on a connection
    of its own (a test runs both).

    With ``idle_heartbeats`` a heartbeat costs nothing per follower either. A
    follower that knows its term's leader (:attr:`Elector.lease_from`) would do
    only one thing at that leader's next heartbeat: renew its lease and redraw
    its timer. So the host decodes the heartbeat once, finds with one array
    compare the followers for which it is only that (same leader, same term,
    same roster, nothing else in their mail), and holds it for them instead of
    posting it; after :meth:`due`, :meth:`settle` posts it to those due anyway
    and takes it for the others: it records when it came, how many came, and
    each one's battery then (the score's input; the robot's own reading, as
    the caller hands it), and wakes the elector no later than its earliest
    possible deadline, the heartbeat's time plus the minimum election timeout.
    Before the elector next ticks, or when that moment comes, the host replays
    them (:meth:`Elector.renew`), the robot scoring itself from that battery as
    it would have then (the scorer its robot gave, :meth:`scores`): its lease,
    its timer and its generator's draws are those of a tick at every
    heartbeat, and it is ticked only when its real deadline passes. A follower
    whose leader is alive and heard is then never ticked at all.

    Args:
        bus: the host's connection.
        swarm: the swarm's name.
        key: the swarm's key.
        idle_heartbeats: take renewing heartbeats for the electors whose robots gave a
            scorer (see above); the caller must then :meth:`settle` every cycle.
    """

    _ARRAYS: ClassVar[dict[str, object]] = {  # by robot id, and what a robot not hosted has
        "_joined": False,
        "_unread": False,  # frames in its mail
        "_wake": math.inf,  # when its elector next needs a tick
        "_lo": 0.0,  # its minimum election timeout
        "_follows": -1,  # the leader whose heartbeat only renews its lease (Elector.lease_from), or -1
        "_term": 0,  # its term, while it follows
        "_roster": -1,  # its roster, as a number (ElectionHost._rosters)
        "_held": 0,  # renewing heartbeats held for it this cycle (collect to settle)
        "_beats": 0,  # renewing heartbeats taken for it since its last tick
        "_heard_at": -math.inf,  # when the last of those came
        "_gauge": 0.0,  # its battery then
    }

    def __init__(self, bus: Bus, swarm: str, key: Key = None, idle_heartbeats: bool = False) -> None:
        self._sub = bus.subscribe(election_pattern(swarm))
        self.inbox = Inbox(key, keys.sender)
        self.idle_heartbeats = idle_heartbeats
        self._electors: dict[int, Elector] = {}
        self._mail: dict[int, list[Frame]] = {}
        for name, fill in self._ARRAYS.items():
            setattr(self, name, np.full(0, fill))
        self._rosters: dict[bytes, int] = {}  # every roster (its wire form) an elector reported, numbered
        self._scorers: dict[int, Callable[[float], float]] = {}  # a robot's score from its battery
        self._held_frames: list[tuple[Frame, NDArray[np.bool_]]] = []  # this cycle's, and for whom
        self._counted: Counter[str] = Counter()  # the inbox's drops handed on to the electors

    def join(self, elector: Elector) -> None:
        """Host ``elector`` (a rebooted robot's replaces its old one); it is due at once."""
        robot = elector.robot
        if robot >= len(self._wake):
            size = max(robot + 1, 2 * len(self._wake))
            for name, fill in self._ARRAYS.items():
                old = getattr(self, name)
                grown = np.full(size, fill, dtype=old.dtype)
                grown[: len(old)] = old
                setattr(self, name, grown)
        self._forget(robot)
        self._scorers.pop(robot, None)
        self._electors[robot] = elector
        self._mail[robot] = []
        self._joined[robot] = True
        self._wake[robot] = -math.inf
        self._lo[robot] = elector.config.election_timeout[0]

    def leave(self, elector: Elector) -> None:
        """``elector`` is closed: what it had not read yet is dropped with it."""
        robot = elector.robot
        if self._electors.get(robot) is elector:
            del self._electors[robot], self._mail[robot]
            self._scorers.pop(robot, None)
            self._forget(robot)

    def _forget(self, robot: int) -> None:
        """No elector of ``robot``'s here: nothing held, taken or posted for it."""
        for name, fill in self._ARRAYS.items():
            getattr(self, name)[robot] = fill
        for _, held in self._held_frames:
            held[robot] = False

    def collect(self) -> None:
        """Drain the connection once: every frame accepted once, handed to the electors it is for.

        A frame dropped (forged, replayed, ...) is counted in the inbox of every
        elector it was for, as each would have counted it on a connection of its own.
        With ``idle_heartbeats``, a heartbeat that only renews a follower's lease is
        held for it (until :meth:`settle`) rather than posted.
        """
        for robot in np.flatnonzero(self._held).tolist():  # held in a cycle nobody settled: posted
            self._post_held(robot)
        self._held_frames.clear()
        electors, dropped = self._electors, self.inbox.dropped
        for message in self._sub.drain():
            key = message.key
            head, _, last = key.rpartition("/")
            if last == "election":  # a broadcast: for everyone but its sender
                sender, target = keys.robot_of(key), None
            elif head.endswith("/election") and last.isdigit() and int(last) in electors:
                sender, target = None, int(last)
            else:
                continue  # an answer for a robot not hosted here
            before = sum(dropped.values())
            frame = self.inbox.accept(message.payload, key)
            if frame is None:
                if sum(dropped.values()) > before:
                    reason = next(r for r, count in dropped.items() if count > self._counted[r])
                    self._counted[reason] += 1
                    for robot in [target] if target is not None else [r for r in electors if r != sender]:
                        electors[robot].inbox.dropped[reason] += 1
                continue
            if target is not None:
                if target != frame.sender:
                    self._post(target, frame)
                continue
            targets = self._joined
            renewing = self._renewing(frame)
            if renewing is not None:
                self._held_frames.append((frame, renewing))
                self._held += renewing
                targets = targets & ~renewing
            for robot in np.flatnonzero(targets).tolist():
                if robot != sender and robot != frame.sender:
                    self._post(robot, frame)
        for robot in np.flatnonzero((self._held > 0) & self._unread).tolist():
            self._post_held(robot)  # more came for it after: it reads them all, in order

    def _renewing(self, frame: Frame) -> NDArray[np.bool_] | None:
        """Which electors ``frame`` would only renew the lease of (a heartbeat, decoded once as each
        elector's ``_unpack`` would), if any may be held; ``None`` if none."""
        if not self.idle_heartbeats or frame.kind != Kind.HEARTBEAT:
            return None
        payload, size = frame.payload, HEARTBEAT.size
        if len(payload) < size + COUNT.size:
            return None
        (count,) = COUNT.unpack_from(payload, size)
        (score,) = HEARTBEAT.unpack_from(payload)
        if len(payload) != size + COUNT.size + 2 * count or not math.isfinite(score):
            return None  # each elector counts it as bad_payload
        roster = self._rosters.get(payload[size:])
        if roster is None:
            return None  # no follower has the sender's roster: each learns from it
        same = (self._follows == frame.sender) & (self._term == frame.term) & (self._roster == roster)
        return same & ~self._unread

    def _post(self, robot: int, frame: Frame) -> None:
        self._mail[robot].append(frame)
        self._unread[robot] = True

    def _post_held(self, robot: int) -> None:
        """What was held for ``robot`` goes into its mail, ahead of what came after."""
        self._mail[robot][:0] = [frame for frame, held in self._held_frames if held[robot]]
        self._held[robot] = 0
        self._unread[robot] = True

    def mail(self, robot: int) -> list[Frame]:
        """What arrived for ``robot``'s elector since it last looked (it looks in its tick)."""
        frames = self._mail[robot]
        if frames:
            self._mail[robot] = []
            self._unread[robot] = False
        return frames

    def wake_at(self, robot: int, t: float, lease: tuple[int, int, bytes] | None = None) -> None:
        """``robot``'s elector next needs a tick at ``t`` (its :attr:`Elector.next_wake`); ``lease``:
        ``(leader, term, roster)`` if that leader's heartbeat would only renew its lease
        (:attr:`Elector.lease_from`, its term, its roster's wire form)."""
        self._wake[robot] = t
        if lease is None or robot not in self._scorers:
            self._follows[robot] = -1
        else:
            leader, self._term[robot], roster = lease
            self._follows[robot] = leader
            self._roster[robot] = self._rosters.setdefault(roster, len(self._rosters))

    def due(self, t: float, n: int) -> NDArray[np.bool_]:
        """``(n,)`` which of robots ``0..n-1`` have an elector with frames to read or a timer due at ``t``.

        An elector a heartbeat is held for is not due for its timer: the heartbeat restarts it.
        One whose heartbeats were taken is renewed from them once its lease may lapse, and is
        due when its deadline, now known, passes.
        """
        for robot in np.flatnonzero((self._beats > 0) & (self._wake <= t)).tolist():
            self._renew(robot)
        m = min(n, len(self._wake))
        due = np.zeros(n, dtype=bool)
        due[:m] = ((self._wake[:m] <= t) & (self._held[:m] == 0)) | self._unread[:m]
        return due

    def settle(self, t: float, due: NDArray[np.bool_], battery: NDArray[np.float64]) -> None:
        """The heartbeats held this cycle: posted to the electors ``due`` ticks anyway (``(n,)``, by
        robot), taken for the others, with ``battery`` (``(n,)``, by robot), each one's charge now.

        An elector they are taken for is woken when its lease may lapse (now plus its minimum
        election timeout), if nothing else wakes it first. Those ``due`` are renewed from what
        was taken for them before, ready to tick.
        """
        held = np.flatnonzero(self._held)
        if len(held):
            for robot in held[due[held]].tolist():
                self._post_held(robot)
            idle = held[~due[held]]
            self._beats[idle] += self._held[idle]
            self._heard_at[idle] = t
            self._gauge[idle] = battery[idle]
            self._wake[idle] = t + self._lo[idle]
            self._held[idle] = 0
            self._held_frames.clear()
        m = min(len(due), len(self._beats))
        for robot in np.flatnonzero(due[:m] & (self._beats[:m] > 0)).tolist():
            self._renew(robot)

    def scores(self, robot: int, scorer: Callable[[float], float]) -> None:
        """``robot``'s score is ``scorer(battery)`` (its battery alone): its leader's heartbeats may be
        taken for it (with ``idle_heartbeats``). Given again by each elector of the robot's that joins."""
        self._scorers[robot] = scorer

    def _renew(self, robot: int) -> None:
        """``robot``'s elector takes the heartbeats taken for it, scored from its battery then."""
        beats, self._beats[robot] = int(self._beats[robot]), 0
        elector = self._electors[robot]
        elector.renew(float(self._heard_at[robot]), beats, self._scorers[robot](float(self._gauge[robot])))
        self._wake[robot] = elector.next_wake

    def holds(self, robot: int) -> bool:
        """Whether heartbeats were taken for ``robot``'s elector that it has not renewed from yet."""
        return bool(self._beats[robot])

    def close(self) -> None:
        """Stop listening (the bus is the caller's)."""
        self._sub.close()
