"""A follower's use of its range-and-bearing readings on whole arrays against the reading-by-reading
code it replaced (commit 323b152), bit for bit: which readings it keeps and where they put the robots
(:func:`agents.flock.ahead_sightings`), and the turn it fits from them (:class:`SightedTurn`)."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.flock import OWN, ahead_sightings
from agents.sighted_turn import TURN_SPREAD, TURN_TRAVEL, SightedTurn


def reference_ahead_sightings(pose, robot, leader, slots, targets, distances, bearings):
    table = np.asarray(slots, dtype=np.float64)
    reach = np.hypot(*(table - table[leader]).T)
    targets = np.asarray(targets, dtype=np.int64)
    keep = (targets == leader) | ((targets != robot) & (reach[targets] < reach[robot] - 1e-9))
    x, y, th = (float(v) for v in pose)
    seen = [
        np.array([x + float(d) * math.cos(th + float(b)), y + float(d) * math.sin(th + float(b))])
        for d, b in zip(distances[keep], bearings[keep], strict=True)
    ]
    seen.append(np.asarray(pose, dtype=np.float64)[:2])
    return np.array(seen).reshape(-1, 2), np.vstack([table[targets[keep]], OWN])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.booleans())
def test_ahead_sightings_are_the_references(seed, n, as_tuples):
    """Slots as a mission's tuple or as a plan's array; targets any robots, the leader and the
    follower among them at times; readings from far round the circle."""
    gen = np.random.default_rng(seed)
    table = gen.normal(0, 5, (n, 2)).round(1)
    slots = tuple(map(tuple, table.tolist())) if as_tuples else table
    robot, leader = gen.integers(0, n, 2)
    targets = np.sort(gen.choice(n, gen.integers(0, n + 1), replace=False))
    distances, bearings = gen.uniform(0, 20, len(targets)), gen.uniform(-np.pi, np.pi, len(targets))
    pose = gen.normal(0, 10, 3)
    got = ahead_sightings(pose, robot, leader, slots, targets, distances, bearings)
    want = reference_ahead_sightings(pose, robot, leader, slots, targets, distances, bearings)
    for a, b in zip(got, want, strict=True):
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


class ReferenceTurn:
    """:class:`SightedTurn` as it was (commit 323b152): a dict of sums per slot, sighting by sighting."""

    def __init__(self):
        self._sums = {}
        self._at = None

    def fit(self, ahead, seen, expected, slots):
        at, self._at = self._at, ahead.copy()
        sums = self._sums
        if at is not None:
            fade = math.exp(-math.hypot(*(ahead - at)) / TURN_TRAVEL)
            for key in list(sums):
                sums[key] *= fade
                if sums[key][0] < 1e-3:
                    del sums[key]
        for a, b, slot in zip(seen, expected, slots, strict=True):
            track = sums.setdefault((float(slot[0]), float(slot[1])), np.zeros(9))
            track += (1.0, a[0], a[1], b[0], b[1], b[0] * a[0], b[0] * a[1], b[1] * a[0], b[1] * a[1])
        h = np.zeros(4)
        weight = 0.0
        for w, ax, ay, bx, by, *ba in sums.values():
            if w > 0:
                h += np.array(ba) - np.array([bx * ax, bx * ay, by * ax, by * ay]) / w
                weight += w
        if weight > 0 and h[0] + h[3] > TURN_SPREAD * weight:
            return math.atan2(h[1] - h[2], h[0] + h[3])
        return None


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.05, 0.5, 8.0]))
def test_the_fit_is_the_references_cycle_for_cycle(seed, stride):
    """Slots seen, lost (faded out by a long stride) and seen again, some twice in one cycle, one
    as both 0.0 and −0.0; the leader going round a bend with a turn and an offset in what is seen."""
    gen = np.random.default_rng(seed)
    pool = np.r_[gen.normal(0, 3, (8, 2)).round(2), [[0.0, -1.5], [-0.0, -1.5]]]
    fit, reference = SightedTurn(), ReferenceTurn()
    ahead = np.zeros(2)
    angle = gen.uniform(-0.1, 0.1)
    c, s = math.cos(angle), math.sin(angle)
    for _ in range(60):
        ahead = ahead + gen.normal(0, stride, 2)
        slots = pool[gen.choice(len(pool), gen.integers(1, 7))]
        expected = ahead + slots + gen.normal(0, 0.01, slots.shape)
        seen = expected @ np.array([[c, s], [-s, c]]) + gen.normal(0, 0.05, slots.shape)
        got, want = fit.fit(ahead, seen, expected, slots), reference.fit(ahead, seen, expected, slots)
        assert repr(got) == repr(want)  # the same float to the last bit (and sign), or both None
