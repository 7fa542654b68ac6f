"""A follower's use of its range-and-bearing readings, compiled (agents/sighting_kernels.py), against the
numpy code it replaced, bit for bit: which readings it keeps and where they put the robots
(:func:`agents.sighting_kernels.place`), the turn it fits from them (:func:`fit_turn`) and the
correction it makes (:meth:`agents.flock.FollowerFlock.see`); and a hosted flock that takes a
cycle's queued readings of all its robots at once against each robot taking its own alone."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.eightstar import StarCodec
from agents.estimator import EstimatorConfig, LeaderEstimator
from agents.flock import MOVING, OWN, FlockSeat, FollowerFlock
from agents.follower import FollowerBrain
from agents.hosting import FlockHost
from agents.leader import LeaderBrain, symbols_key
from agents.pursuit import PursuitConfig
from agents.sighted_turn import SightedTurns
from agents.sighting_kernels import SEEN_GATE_M, SEEN_STALE_S, TURN_SPREAD, TURN_TRAVEL, fit_turn
from agents.sightings import SightingQueue, Sightings
from comms.bus import LocalNetwork

PERIOD = 0.1


def reference_ahead_sightings(pose, robot, leader, slots, targets, distances, bearings):
    """The readings a follower closes its loop on, reading by reading (commit 323b152)."""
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
@given(st.integers(0, 2**32 - 1), st.integers(2, 60), st.integers(1, 6), st.booleans())
def test_placed_sightings_are_the_references(seed, n, robots, as_tuples):
    """Several robots' readings queued and placed in one call, each as the reference places it alone:
    slots as a mission's tuple or as a plan's array; targets any robots, the leader and the observer
    among them at times; readings from far round the circle."""
    gen = np.random.default_rng(seed)
    table = gen.normal(0, 5, (n, 2)).round(1)
    slots = tuple(map(tuple, table.tolist())) if as_tuples else table
    queue, wanted = SightingQueue(), []
    for row in range(robots):
        robot, leader = gen.choice(n, 2, replace=False)
        targets = np.sort(gen.choice(n, gen.integers(0, n + 1), replace=False))
        distances, bearings = gen.uniform(0, 20, len(targets)), gen.uniform(-np.pi, np.pi, len(targets))
        pose = gen.normal(0, 10, 3)
        sightings = Sightings(1.0, pose, int(leader), slots, targets, distances, bearings, 1.0)
        queue.add(row, int(robot), sightings, np.zeros(2))
        wanted.append(reference_ahead_sightings(pose, robot, leader, slots, targets, distances, bearings))
    placed = queue.take()
    assert not len(queue) and placed.rows.tolist() == list(range(robots))
    for i, (seen, their_slots) in enumerate(wanted):
        lo, hi = placed.bounds[i], placed.bounds[i + 1]
        assert np.array_equal(placed.seen[lo:hi], seen)
        assert np.array_equal(placed.slots[lo:hi], their_slots, equal_nan=True)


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


def _fit(turns, row, ahead, seen, expected, slots):
    """One row's fit through the compiled one, as the correction runs it: ``None`` for no turn."""
    rows = np.array([row])
    turns.reserve(rows, np.array([len(slots)]))
    fitted = np.empty(1)
    travel = turns.travel(rows, ahead[None])[0]
    fit_turn(
        row, travel, ahead, seen, expected, slots, turns.known, turns.sums, turns.count, turns.at, fitted
    )
    return None if math.isnan(fitted[0]) else float(fitted[0])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.05, 0.5, 8.0]))
def test_the_fit_is_the_references_cycle_for_cycle(seed, stride):
    """Slots seen, lost (faded out by a long stride) and seen again, some twice in one cycle, one
    as both 0.0 and −0.0; the leader going round a bend with a turn and an offset in what is seen;
    three robots' fits in one table, in turns, each its own (its room grown as it sees more)."""
    gen = np.random.default_rng(seed)
    pool = np.r_[gen.normal(0, 3, (8, 2)).round(2), [[0.0, -1.5], [-0.0, -1.5]]]
    turns = SightedTurns(3, capacity=1)
    references = [ReferenceTurn() for _ in range(3)]
    ahead = np.zeros(2)
    angle = gen.uniform(-0.1, 0.1)
    c, s = math.cos(angle), math.sin(angle)
    for _ in range(60):
        ahead = ahead + gen.normal(0, stride, 2)
        row = int(gen.integers(0, 3))
        slots = pool[gen.choice(len(pool), gen.integers(1, 7))]
        expected = ahead + slots + gen.normal(0, 0.01, slots.shape)
        seen = expected @ np.array([[c, s], [-s, c]]) + gen.normal(0, 0.05, slots.shape)
        got = _fit(turns, row, ahead, seen, expected, slots)
        want = references[row].fit(ahead, seen, expected, slots)
        assert repr(got) == repr(want)  # the same float to the last bit (and sign), or both None


def test_the_fit_finds_the_turn_between_the_tracks():
    """The leader 4 m ahead, seen turned by 0.02 rad, going round a 10 m bend."""
    turns, turn, angle = SightedTurns(1), None, 0.02
    c, s = np.cos(angle), np.sin(angle)
    for k in range(100):
        a = 0.01 * k
        where = np.array([[10 * np.sin(a), 10 - 10 * np.cos(a)]])
        seen = where @ np.array([[c, s], [-s, c]]) + [0.3, -0.1]
        turn = _fit(turns, 0, where[0], seen, where, np.zeros((1, 2)))
    assert round(turn, 6) == 0.02


def reference_see(flock, turns, seen_at, row, now, seen, slots, tau):
    """:meth:`FollowerFlock.see` as it was in numpy (commit c7b0384), on ``flock``'s arrays, with its
    per-row fits ``turns`` (:class:`ReferenceTurn`) and ``seen_at`` (dicts by row)."""
    t = flock._stream.t
    seen = np.asarray(seen, dtype=np.float64).reshape(-1, 2)
    if t is None or flock._awaiting or not len(seen) or now - t > SEEN_STALE_S:
        return
    ahead = flock._stream.position + flock._stream.velocity * max(now - t, 0.0)
    slots = np.asarray(slots, dtype=np.float64).reshape(-1, 2)
    itself = np.isnan(slots[:, 0])
    leader = (slots[:, 0] == flock.leader_slot[0]) & (slots[:, 1] == flock.leader_slot[1])
    if itself.any():
        moving = math.hypot(*flock.slot_velocity[row]) > MOVING
        keep = ~itself & (leader | moving)
        lag = seen[itself][0] - (flock.slot[row] + flock.slot_velocity[row] * max(now - t, 0.0))
        seen, slots, leader = seen[keep], slots[keep], leader[keep]
        seen[~leader] -= lag
        if not len(seen):
            return
    angle = flock._heading + flock.turn[row]
    c, s = math.cos(angle), math.sin(angle)
    v = slots - flock.leader_slot
    relative = c * v + np.array([-s, s]) * v[:, ::-1]
    q = ahead + relative - flock.offset[row]
    c0, s0 = flock._own_cos[row], flock._own_sin[row]  # the robot's start heading
    expected = flock.start[row, :2] + (c0 * q + np.array([-s0, s0]) * q[:, ::-1])
    errors = seen - expected
    near = leader | (np.hypot(*(errors - flock.correction[row]).T) < SEEN_GATE_M)
    if not near.any():
        return
    if math.hypot(*flock._stream.velocity) > MOVING:
        turn = turns.setdefault(row, ReferenceTurn()).fit(ahead, seen[near], expected[near], slots[near])
        if turn is not None:
            flock.turn[row] = turn
    error = errors[near].mean(axis=0)
    dt = now - seen_at.get(row, now - 0.1)
    seen_at[row] = now
    step = (error - flock.correction[row]) * min(max(dt, 0.0) / tau, 1.0)
    flock.correction[row] += step
    flock.slot[row] += step


def _leader_and_flocks(count, k, gen):
    """A leader and ``count`` flocks of the same ``k`` robots (random slots and start poses) on its stream."""
    network = LocalNetwork()
    estimator = LeaderEstimator(EstimatorConfig("fused", 0.0))
    leader = LeaderBrain(0, StarCodec(feedback=True), estimator, network.connect(), "t", period=PERIOD)
    offsets = gen.normal(0, 2, (k, 2)).round(1) - [3.0, 0.0]
    starts = np.c_[offsets + gen.normal(0, 0.1, (k, 2)), gen.normal(0, 0.05, k)]
    flocks = [
        FollowerFlock(
            range(1, k + 1),
            leader.codec,
            network.connect(),
            symbols_key("t", 0),
            starts,
            offsets,
            [PursuitConfig()] * k,
        )
        for _ in range(count)
    ]
    return leader, flocks, offsets


def _drive(leader, k):
    """The leader speeds up to 0.5 m/s for 1 s, then goes round a 10 m bend."""
    t = k * PERIOD
    leader.on_imu(t, [0.5, 0.0] if k <= 10 else [0.0, 0.025], 0.0 if k <= 10 else 0.05)
    leader.tick()
    return t


def _sightings(flock, row, offsets, gen):
    """What robot ``row`` might see: the leader and some of the others near where the stream puts
    them (a few far off, some twice, the leader's slot as −0.0), and itself (:data:`OWN`) at times."""
    picks = gen.choice(len(offsets), gen.integers(0, 5))
    slots = np.r_[[[0.0, -0.0]] if gen.random() < 0.8 else np.zeros((0, 2)), offsets[picks]]
    ahead = flock._stream.position
    angle = flock._heading + flock.turn[row]
    c, s = math.cos(angle), math.sin(angle)
    rel = slots @ np.array([[c, s], [-s, c]]) - flock.offset[row]
    seen = flock.start[row, :2] + ahead + rel + flock.correction[row] + gen.normal(0, 0.1, slots.shape)
    seen[gen.random(len(seen)) < 0.1] += 2.0
    if gen.random() < 0.7:
        seen, slots = np.r_[seen, flock.slot[row : row + 1] - 0.02], np.r_[slots, OWN]
    return seen, slots


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_the_correction_is_the_numpy_ones_row_for_row(seed):
    """A flock of five on a leader going round a bend: each robot's sightings of a cycle taken by the
    compiled pass, against the numpy code taking them on a twin flock, every slot, correction and
    turn equal to the last bit after every cycle; one robot at times stops seeing, and the stream
    at times falls silent."""
    gen = np.random.default_rng(seed)
    leader, (flock, twin), offsets = _leader_and_flocks(2, 5, gen)
    turns, seen_at = {}, {}
    silent = False
    for k in range(1, 161):
        if not silent:
            t = _drive(leader, k)
            flock.receive()
            twin.receive()
        silent = gen.random() < 0.05
        now = k * PERIOD
        for row in range(5):
            if row == 4 and gen.random() < 0.5:
                continue
            seen, slots = _sightings(flock, row, offsets, gen)
            tau = float(gen.choice([0.05, 1.0, 5.0]))
            flock.see(row, now, seen, slots, tau)
            reference_see(twin, turns, seen_at, row, now, seen, slots, tau)
        for name in ("slot", "correction", "turn", "slot_velocity"):
            assert np.array_equal(getattr(flock, name), getattr(twin, name)), (name, t)
    assert np.count_nonzero(flock.turn) and np.count_nonzero(flock.correction)


def _readings(gen, n):
    """A cycle's readings of the leader (robot 0) and some of robots ``1..n-1``: targets, distances,
    bearings."""
    targets = np.r_[0, np.sort(gen.choice(np.arange(1, n), gen.integers(0, n), replace=False))]
    return targets, gen.uniform(0.5, 6.0, len(targets)), gen.uniform(-np.pi, np.pi, len(targets))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_a_hosted_flock_takes_its_robots_readings_as_each_robot_alone(seed):
    """Four robots: seats of one host's flock, whose readings are queued and taken together when the
    host flushes, against four lone robots (each a flock of one, :class:`FollowerBrain`) taking the
    same readings at once: the same corrections (as handed back to each brain), slots and turns."""
    gen = np.random.default_rng(seed)
    network = LocalNetwork()
    estimator = LeaderEstimator(EstimatorConfig("fused", 0.0))
    leader = LeaderBrain(0, StarCodec(feedback=True), estimator, network.connect(), "t", period=PERIOD)
    n = 5
    slots = tuple((-1.0 * (i // 2 + (i > 0)), 0.8 * (i % 2) - 0.4 * (i > 0)) for i in range(n))
    host = FlockHost(network.connect(), leader.codec)
    seats, lone = [], []
    for robot in range(1, n):
        start = (*slots[robot], 0.0)
        seats.append(host.seat(robot, symbols_key("t", 0), 0, start, slots[robot], PursuitConfig(), False))
        lone.append(
            FollowerBrain(
                robot,
                leader.codec,
                network.connect(),
                symbols_key("t", 0),
                start,
                slots[robot],
                PursuitConfig(),
            )
        )
    assert len({seat.flock for seat in seats}) == 1
    for k in range(1, 121):
        host.next_cycle()
        t = _drive(leader, k)
        for seat, brain in zip(seats, lone, strict=True):
            seat.receive()
            brain.receive()
        handed = []
        for seat, brain in zip(seats, lone, strict=True):
            pose = (*(brain.slot[0] + gen.normal(0, 0.05, 2)), gen.normal(0, 0.02))
            _, distances, bearings = readings = _readings(gen, n)
            gap = brain._stream.position + gen.normal(0, 0.05, 2) - pose[:2]  # the leader, about where it is
            distances[0], bearings[0] = math.hypot(*gap), math.atan2(gap[1], gap[0]) - pose[2]
            sightings = Sightings(t, pose, 0, slots, *readings, tau=1.0)
            handed.append(seat.see_robots(sightings))
            alone = brain.see_robots(sightings)
            assert np.array_equal(alone, brain.correction[0])
        host.flush()
        for seat, brain, correction in zip(seats, lone, handed, strict=True):
            assert np.array_equal(correction, brain.correction[0])
            for name in ("slot", "correction", "slot_velocity"):
                assert np.array_equal(getattr(seat, name), getattr(brain, name)), (name, t)
            assert seat.flock.turn[seat.row] == brain.turn[0]
    assert all(brain.turn[0] != 0.0 for brain in lone)


def test_a_robots_readings_wait_for_the_flush_and_a_second_cycles_first_takes_the_first():
    """Queued readings change nothing until the flock is flushed; the correction handed back holds
    the one before until then. A row queued twice has its first readings taken before the second is
    queued, as two flushes would."""
    gen = np.random.default_rng(7)
    leader, (flock, twin), offsets = _leader_and_flocks(2, 3, gen)
    slots = ((0.0, 0.0), *map(tuple, offsets.tolist()))
    for k in range(1, 31):
        t = _drive(leader, k)
        flock.receive()
        twin.receive()
    readings = [_readings(gen, 4) for _ in range(2)]
    pose = (*(flock.slot[0] + 0.05), 0.01)
    before = flock.correction.copy()
    handed = flock.queue_readings(0, Sightings(t, pose, 0, slots, *readings[0], tau=0.5))
    assert np.array_equal(flock.correction, before) and np.array_equal(handed, before[0])
    flock.queue_readings(0, Sightings(t + 0.1, pose, 0, slots, *readings[1], tau=0.5))
    assert not np.array_equal(handed, before[0])
    assert np.array_equal(handed, twin_taken(twin, t, pose, slots, readings[0]))
    flock.flush()
    twin_taken(twin, t + 0.1, pose, slots, readings[1])
    assert np.array_equal(flock.correction, twin.correction) and np.array_equal(flock.slot, twin.slot)


def twin_taken(flock, t, pose, slots, readings):
    """``readings`` of row 0 queued and taken at once: its correction."""
    correction = flock.queue_readings(0, Sightings(t, pose, 0, slots, *readings, tau=0.5))
    flock.flush()
    return correction


def test_a_seats_readings_wait_for_its_flocks_flush():
    """A seat's readings are its flock's, taken when its host flushes (a seat with no host, the
    simulator's view of a hosted follower, queues on the flock alike)."""
    gen = np.random.default_rng(3)
    leader, (flock,), offsets = _leader_and_flocks(1, 2, gen)
    slots = ((0.0, 0.0), *map(tuple, offsets.tolist()))
    for k in range(1, 21):
        t = _drive(leader, k)
        flock.receive()
    seat = FlockSeat(flock, 1)
    before = flock.correction.copy()
    seat.see_robots(Sightings(t, (*flock.slot[1], 0.0), 0, slots, [0], [3.0], [0.0], tau=0.5))
    assert np.array_equal(flock.correction, before)
    flock.flush()
    assert not np.array_equal(flock.correction[1], before[1])
    assert np.array_equal(flock.correction[0], before[0])
