"""A robot's leadership score: how well placed it is to lead, the one rule every elector uses.

The election (:mod:`agents.election`) leaves the choice of leader to a score
each robot computes for itself from what it knows: its battery, how near the
goal it is, whether its kinematics suit leading, and how far the formation's
frame would turn if it took the lead now. The rule lives here once, for the
robots hosted in ``swarm run`` and for a robot in its own process.
"""

from __future__ import annotations

import math

SUITABILITY = {"diff": 1.0, "ackermann": 0.7}
"""A differential robot suits leading better than a car, which cannot turn on the spot."""

TURN_FREE = 0.02
"""rad: a heading step at a handover up to this costs nothing in the score. The followers turn
their slots with their leader's heading, so a new leader heading ``Δ`` off the old one moves a
slot ``d`` away by about ``Δ·d``: 0.06 m at this step for a slot 3 m off, within what the
followers' tracking moves anyway."""

TURN_FULL = 0.05
"""rad: from this heading step on (0.15 m at 3 m), the score loses all of :data:`TURN_PENALTY`."""

TURN_PENALTY = 0.3
"""What the worst heading step takes off the score: more than the voters' margin
(``ElectionConfig.score_margin``, 0.1), so a robot that would keep the frame refuses one that
would turn it, and, with the shipped score weights, more than the random part of the election
timeout, so it times out first."""


def _unit(x: float) -> float:
    """``x`` clipped to [0, 1]."""
    return min(max(x, 0.0), 1.0)


def heading_offset(curvature: float, dx: float, dy: float) -> float:
    """rad: how much another robot heads off the leader on an arc of ``curvature`` (1/m, left
    positive) when its slot is ``(dx, dy)`` from the leader's, in the formation's frame.

    The formation turns as one body about the arc's centre, ``1/curvature`` to
    the leader's left; each robot drives at right angles to the line from that
    centre, so a robot ahead of the leader (``dx > 0``) heads into the turn.

    >>> round(heading_offset(0.05, -1.5, 1.5), 4)  # one rank behind, on the inside: heads out of it
    -0.0809
    >>> heading_offset(0.05, 0.0, -3.0) == heading_offset(0.0, -3.0, 0.0) == 0.0  # same rank; straight
    True
    """
    return math.atan2(curvature * dx, 1.0 - curvature * dy)


def leadership_score(battery: float, nearness: float, kind_suits: float, turn: float = 0.0) -> float:
    """``0.5·battery + 0.2·suitability + 0.3·nearness − bend``, clipped to [0, 1]: one robot's score.

    ``battery`` is the charge as a fraction (clipped to [0, 1]), ``nearness``
    is 1 at the goal and 0 as far from it as the robot started, or farther
    (:class:`agents.role.Role`: no robot knows the others' distances; with no
    goal, the scenario's designated leader has nearness 1 until the first
    election, so it usually goes first), ``kind_suits`` is :data:`SUITABILITY`
    of its kind. ``turn`` is :func:`heading_offset` of this robot from the leader
    it follows (0 for the leader itself, or on a straight line): ``bend`` grows
    from 0 at :data:`TURN_FREE` to :data:`TURN_PENALTY` at :data:`TURN_FULL`, so
    that when a leader is lost in a bend, a robot in its rank, which heads as it
    did, takes over and the formation's frame does not turn. Plain floats:
    every robot computes its own, each time its elector runs (on numpy scalars
    the clips cost some 20 µs, more than the rest of a follower's decision).

    >>> leadership_score(1.0, 0.0, SUITABILITY["diff"])
    0.7
    >>> round(leadership_score(0.5, 1.0, 0.7), 2), round(leadership_score(2.0, 0.0, 0.7), 2)
    (0.69, 0.64)
    >>> leadership_score(1.0, 0.0, 1.0, turn=-0.01), round(leadership_score(1.0, 0.0, 1.0, turn=0.08), 2)
    (0.7, 0.4)
    """
    bend = TURN_PENALTY * _unit((abs(turn) - TURN_FREE) / (TURN_FULL - TURN_FREE))
    score = 0.5 * _unit(float(battery)) + 0.2 * float(kind_suits)
    return _unit(score + 0.3 * float(nearness) - bend)
