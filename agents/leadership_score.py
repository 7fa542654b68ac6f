"""A robot's leadership score: how well placed it is to lead, the one rule every elector uses.

The election (:mod:`agents.election`) leaves the choice of leader to a score
each robot computes for itself from what it knows: its battery, how near the
goal it is, and whether its kinematics suit leading. The rule lives here once,
for the robots hosted in ``swarm run`` and for a robot in its own process.
"""

from __future__ import annotations

SUITABILITY = {"diff": 1.0, "ackermann": 0.7}
"""A differential robot suits leading better than a car, which cannot turn on the spot."""


def _unit(x: float) -> float:
    """``x`` clipped to [0, 1]."""
    return min(max(x, 0.0), 1.0)


def leadership_score(battery: float, nearness: float, kind_suits: float) -> float:
    """``0.5·battery + 0.2·suitability + 0.3·nearness``, clipped to [0, 1]: one robot's score.

    ``battery`` is the charge as a fraction (clipped to [0, 1]), ``nearness``
    is 1 at the goal and 0 as far from it as the robot started, or farther
    (:class:`agents.role.Role`: no robot knows the others' distances; with no
    goal, the scenario's designated leader has nearness 1 until the first
    election, so it usually goes first), ``kind_suits`` is :data:`SUITABILITY`
    of its kind. Plain floats: every robot computes its own, each time its
    elector runs (on numpy scalars the two clips cost some 20 µs, more than the
    rest of a follower's decision).

    >>> leadership_score(1.0, 0.0, SUITABILITY["diff"])
    0.7
    >>> round(leadership_score(0.5, 1.0, 0.7), 2), round(leadership_score(2.0, 0.0, 0.7), 2)
    (0.69, 0.64)
    """
    score = 0.5 * _unit(float(battery)) + 0.2 * float(kind_suits)
    return _unit(score + 0.3 * float(nearness))
