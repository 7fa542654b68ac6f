"""Where a leader goes: motion sources that turn the leader's pose into a body twist.

Every source answers ``command(t, pose) -> (v, omega)`` — forward speed in m/s
and turn rate in rad/s — from the leader's current pose ``(x, y, θ)`` in the
world frame, and says when it is ``done``. A twist is what both plants take: a
differential drive directly, an Ackermann car through ``κ = ω/v`` (tan δ = L·κ).
Sources own their state (progress, ramps, random processes) and take time from
the ``t`` they are given, so a run is reproducible from its seed.

The arena is ``[0, w] × [0, h]`` metres, origin at a corner.

Example, a scripted leader:
    >>> leader = Scripted([(0.0, 2.0, 0.5, 0.0), (2.0, 3.0, 0.0, 1.0)])
    >>> leader.command(1.0, np.zeros(3)), leader.command(2.5, np.zeros(3)), leader.done
    ((0.5, 0.0), (0.0, 1.0), False)
    >>> leader.command(3.0, np.zeros(3)), leader.done
    ((0.0, 0.0), True)
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comms import checks
from swarm.sim import patterns


@runtime_checkable
class MotionSource(Protocol):
    """What the simulator asks a leader's motion for, once per control step."""

    @property
    def done(self) -> bool:
        """Whether the motion has ended (the leader then stands still)."""
        ...

    def command(
        self,
        t: float,
        pose: NDArray[np.float64],
        slot: tuple[float, float] = (0.0, 0.0),
        driver: int | None = None,
    ) -> tuple[float, float]:
        """The twist ``(v, omega)`` to apply from time ``t`` at ``pose = (x, y, θ)``.

        ``slot`` is the leader's slot in the formation's frame: a route is the
        formation's (its reference point's, the slot at the origin), so a
        leader in another slot drives the route shifted by its slot. ``driver``
        is the robot that leads (a new one goes on from where the formation is).
        A source that gives a twist, not a path (a script, a walker), ignores both.
        """
        ...


def wrap_angle(a: float) -> float:
    """Wrap an angle to ``[−π, π)``.

    >>> round(wrap_angle(3 * math.pi / 2), 6), round(wrap_angle(-math.pi / 4), 6)
    (-1.570796, -0.785398)
    """
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class RouteFollower:
    """Pure pursuit along a polyline, from rest to a stop at its end.

    Each call finds the closest point on the route, searching only ahead of the
    progress so far (so a route that crosses itself, like the pinwheel, is
    followed in order), takes the point ``lookahead`` metres further along the
    route, and steers on the arc through it: ``κ = 2 sin α / L`` with ``α`` the
    bearing of that point from the heading and ``L`` its distance, ``ω = v·κ``.
    A point behind the leader (``|α| > π/2``) turns it as hard as ``α = ±π/2``
    would, where the textbook law would drive straight on.

    Speed ramps up from rest at ``accel`` and follows ``v = sqrt(2·accel·d)``
    down to a stop, ``d`` being what is left of the route; it is done once within
    ``tolerance`` of the last waypoint near the route's end. For an Ackermann
    leader use a longer lookahead (about twice the wheelbase or more) and its
    ``max_curvature``.

    Args:
        waypoints: ``(m, 2)`` metres in the world frame, in driving order.
        speed: cruise speed, m/s.
        lookahead: pursuit distance along the route, m.
        accel: speed-up and slow-down rate, m/s².
        tolerance: how close to the last waypoint counts as arrived, m.
        max_curvature: largest |κ| commanded, 1/m (``None``: unlimited).
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        speed: float = 0.5,
        lookahead: float = 0.5,
        accel: float = 0.5,
        tolerance: float = 0.1,
        max_curvature: float | None = None,
    ) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"waypoints must be a finite (m, 2) array, got shape {pts.shape}")
        keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
        pts = pts[keep]
        if len(pts) < 2:
            raise ValueError("waypoints must hold at least two distinct points")
        self.speed = checks.positive("speed", speed)
        self.lookahead = checks.positive("lookahead", lookahead)
        self.accel = checks.positive("accel", accel)
        self.tolerance = checks.positive("tolerance", tolerance)
        self.max_curvature = (
            None if max_curvature is None else checks.positive("max_curvature", max_curvature)
        )
        self.waypoints = pts
        self._seg = np.diff(pts, axis=0)
        self._len = np.hypot(self._seg[:, 0], self._seg[:, 1])
        self._start = np.concatenate([[0.0], np.cumsum(self._len)[:-1]])
        self.length = float(self._start[-1] + self._len[-1])
        from swarm.sim.kernels import route_closest  # numba, loaded with the plant's first route

        self._route_closest = route_closest
        self._end = (float(pts[-1, 0]), float(pts[-1, 1]))
        # Python floats for the scalar work of each tick (bisect on a list: np.searchsorted of a scalar
        # costs 10 µs, and arithmetic on numpy scalars several times Python's).
        self._starts, self._lens = self._start.tolist(), self._len.tolist()
        self._points = np.column_stack([pts[:-1], self._seg]).tolist()  # per segment: ax, ay, dx, dy
        self.progress = 0.0
        self._v = 0.0
        self._t: float | None = None
        self._done = False
        self._driver: int | None = None  # the leader it last drove (the first is where the route starts)
        self._driven = False
        self._shift = (0.0, 0.0)  # how far the route has been moved to where the swarm went on from

    @property
    def done(self) -> bool:
        """Arrived within ``tolerance`` of the last waypoint."""
        return self._done

    def command(
        self,
        t: float,
        pose: NDArray[np.float64],
        slot: tuple[float, float] = (0.0, 0.0),
        driver: int | None = None,
    ) -> tuple[float, float]:
        """Pure-pursuit twist at ``pose``; ``(0, 0)`` once done.

        A leader in ``slot`` (the formation's frame) takes the formation's
        reference point to be ``slot`` behind it, turned with the route where
        the reference point is (its own heading would make the point swing as
        it steers: a feedback that can spin a leader in a far slot), measures
        progress and what is left from there, and pursues the lookahead point
        shifted by ``slot`` turned with the route's direction there: it drives
        the route's offset curve. When the ``driver`` changes (a handover) the rest
        of the route is moved so that it goes on from where the reference
        point is now: a new leader drives on from where the swarm is (which
        its followers' streams may have let drift from the route), rather
        than cutting back to where the route was. A slot that moves under the
        same driver (a front handover's re-forming) moves the leader, not the route.
        """
        dt = _step(self._t, t)
        self._t = float(t)
        x, y, theta = _pose(pose)
        if self._done:
            return 0.0, 0.0
        ox, oy = float(slot[0]), float(slot[1])
        c, s = self._direction_at(self.progress)
        rx, ry = x - c * ox + s * oy, y - s * ox - c * oy  # the reference point, as this leader sees it
        if not self._driven:
            self._driven, self._driver = True, driver
        elif driver != self._driver:
            self._driver = driver
            px, py = self._point_at(self.progress)
            self._shift = (rx - px, ry - py)
        sx, sy = self._shift
        x, y, rx, ry = x - sx, y - sy, rx - sx, ry - sy
        self.progress = self._closest(rx, ry, self.progress)
        to_end = math.hypot(self._end[0] - rx, self._end[1] - ry)
        left = self.length - self.progress
        if to_end <= self.tolerance and left <= self.lookahead + self.tolerance:
            self._done, self._v = True, 0.0
            return 0.0, 0.0
        ahead = min(self.progress + self.lookahead, self.length)
        tx, ty = self._point_at(ahead)
        if ox or oy:
            ux, uy = self._direction_at(ahead)
            tx, ty = tx + ux * ox - uy * oy, ty + uy * ox + ux * oy
        dx, dy = tx - x, ty - y
        alpha = wrap_angle(math.atan2(dy, dx) - theta)
        alpha = math.copysign(min(abs(alpha), math.pi / 2), alpha)
        kappa = 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-6)
        if self.max_curvature is not None:
            kappa = _clamp(kappa, -self.max_curvature, self.max_curvature)
        stop = math.sqrt(2.0 * self.accel * max(max(left, to_end) - self.tolerance / 2, 0.0))
        creep = min(0.1 * self.speed, 0.05)  # reach the end despite the discrete stop profile
        self._v = min(self.speed, self._v + self.accel * dt, max(stop, creep))
        return self._v, self._v * kappa

    def _closest(self, x: float, y: float, since: float) -> float:
        """Arc length of the point of the route nearest ``(x, y)``, at or ahead of ``since``, among the
        segments starting within ``max(2·lookahead, 1)`` of it (:func:`~swarm.sim.kernels.route_closest`)."""
        window = since + max(2.0 * self.lookahead, 1.0)
        return self._route_closest(x, y, since, window, self.waypoints, self._start, self._len)

    def _segment_at(self, s: float) -> int:
        return min(max(bisect.bisect_right(self._starts, s) - 1, 0), len(self._starts) - 1)

    def _point_at(self, s: float) -> tuple[float, float]:
        i = self._segment_at(s)
        f = (s - self._starts[i]) / self._lens[i]
        ax, ay, dx, dy = self._points[i]
        return ax + f * dx, ay + f * dy

    def _direction_at(self, s: float) -> tuple[float, float]:
        """The route's unit direction at arc length ``s``."""
        i = self._segment_at(s)
        _, _, dx, dy = self._points[i]
        return dx / self._lens[i], dy / self._lens[i]


def pattern_route(
    name: str,
    size: float,
    origin: ArrayLike,
    heading: float = 0.0,
    samples: int = 400,
) -> NDArray[np.float64]:
    """Waypoints tracing one of the reference paper's patterns (:mod:`swarm.sim.patterns`).

    The pattern is scaled so its diameter (largest distance between two of its
    points) is ``size``, so it fits a ``size × size`` square at any heading;
    rotated so it starts along ``heading``; and moved to start at ``origin``. A
    closed pattern (its last point within two steps of its first) gets its start
    appended, so the route closes.

    >>> route = pattern_route("spiral", 8.0, (10.0, 5.0), math.pi / 2, samples=200)
    >>> route.shape, route[0].tolist()
    ((200, 2), [10.0, 5.0])
    >>> d = route[:, None] - route[None]
    >>> round(float(np.hypot(d[..., 0], d[..., 1]).max()), 9)
    8.0

    Raises:
        ValueError: for an unknown pattern or a bad size or sample count.
    """
    if name not in patterns.PATTERNS:
        raise ValueError(f"unknown pattern {name!r}; known: {', '.join(patterns.PATTERNS)}")
    size = checks.positive("size", size)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 3:
        raise ValueError(f"samples must be an integer of at least 3, got {samples!r}")
    o = np.asarray(origin, dtype=np.float64)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin must be a finite (x, y), got {origin!r}")
    heading = checks.number("heading", heading)
    pattern = patterns.get(name, samples)
    pts = pattern.position - pattern.position[0]
    step = np.hypot(*np.diff(pts, axis=0).T)
    if np.hypot(*(pts[-1] - pts[0])) < 2.0 * np.median(step):
        pts = np.vstack([pts, pts[:1]])
    start = pattern.v0 if np.hypot(*pattern.v0) > 0 else pts[np.argmax(step > 0) + 1]
    turn = heading - math.atan2(start[1], start[0])
    c, s = math.cos(turn), math.sin(turn)
    pts = pts @ np.array([[c, s], [-s, c]])
    return o + pts * (size / _diameter(pts))


MIN_NOISE_DT = 1e-3
"""s; a random walk's processes advance one step at a time, so a finer grid costs a loop per step."""


class RandomWalker:
    """A person wandering the arena: smooth speed and heading, kept off the walls.

    Speed and turn rate are Ornstein–Uhlenbeck processes (mean-reverting random
    walks: the speed wanders around ``speed`` with spread ``speed_sigma`` over
    ``speed_tau`` seconds, the turn rate around zero with spread ``turn_sigma``
    over ``turn_tau``), advanced on a fixed grid of ``noise_dt`` seconds and
    interpolated in between, so the draws depend on time only, never on how
    often the caller asks. Within ``margin`` of a wall the turn rate blends into
    steering towards the arena's centre (fully at the wall), turning back the
    way chosen on entering the margin; the turn rate changes at most
    :attr:`TURN_ACCEL` per second. The speed towards a wall is capped at
    ``speed · distance / margin``, so the walker slows as it nears a wall (and
    turns on the spot if it must) but never reaches it. A walker does not avoid
    robots: it may pass beside and behind followers. It starts from rest and
    speeds up at ``accel``.

    Args:
        rng: the run's generator; the only source of randomness.
        speed: mean walking speed, m/s.
        turn_sigma: stationary spread of the turn rate, rad/s.
        arena: ``(w, h)`` metres, or anything with ``width`` and ``height``.
        margin: distance from a wall at which steering back begins, m.
        speed_sigma: stationary spread of the speed, m/s.
        speed_tau, turn_tau: correlation times, s.
        accel: speed-up rate from rest, m/s².
        noise_dt: the fixed step of the random processes, s.
        duration: seconds after the first call at which it is done (``None``: never).
    """

    STEER_GAIN = 1.5
    """Turn rate per radian of heading error when steering back from a wall, 1/s."""

    MAX_TURN = 2.0
    """Largest turn rate when steering back, rad/s (a brisk turn for a person)."""

    TURN_ACCEL = 4.0
    """Largest change of turn rate, rad/s², so the heading never jerks."""

    def __init__(
        self,
        rng: np.random.Generator,
        speed: float = 1.2,
        turn_sigma: float = 0.4,
        arena: tuple[float, float] = (20.0, 20.0),
        margin: float = 2.0,
        speed_sigma: float = 0.15,
        speed_tau: float = 5.0,
        turn_tau: float = 2.0,
        accel: float = 0.5,
        noise_dt: float = 0.1,
        duration: float | None = None,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.speed = checks.positive("speed", speed)
        self.turn_sigma = checks.nonnegative("turn_sigma", turn_sigma)
        self.arena = _arena(arena)
        self.margin = checks.positive("margin", margin)
        if 2 * self.margin >= min(self.arena):
            raise ValueError(f"margin {self.margin} leaves no room in arena {self.arena}")
        self.speed_sigma = checks.nonnegative("speed_sigma", speed_sigma)
        self.speed_tau = checks.positive("speed_tau", speed_tau)
        self.turn_tau = checks.positive("turn_tau", turn_tau)
        self.accel = checks.positive("accel", accel)
        self.noise_dt = checks.positive("noise_dt", noise_dt)
        if self.noise_dt < MIN_NOISE_DT:  # the processes advance once per noise step, in a loop
            raise ValueError(f"noise_dt must be at least {MIN_NOISE_DT} s, got {noise_dt!r}")
        self.duration = None if duration is None else checks.positive("duration", duration)
        self._rng = rng
        self._t0: float | None = None
        self._t: float | None = None
        self._k = 0  # grid index of the first knot
        self._knots = ((self.speed, 0.0), (self.speed, 0.0))  # (speed, turn) at knots k, k + 1
        self._v = 0.0
        self._w = 0.0
        self._side = 0.0  # +1 turning back left, −1 right, 0 away from the walls

    @property
    def done(self) -> bool:
        """Past ``duration`` (never, without one)."""
        return self.duration is not None and self._t is not None and self._t - self._t0 >= self.duration

    def command(
        self,
        t: float,
        pose: NDArray[np.float64],
        slot: tuple[float, float] = (0.0, 0.0),
        driver: int | None = None,
    ) -> tuple[float, float]:
        """The walker's twist at time ``t`` from ``pose``; ``(0, 0)`` once done (``slot``, ``driver``:
        unused)."""
        dt = _step(self._t, t)
        self._t = float(t)
        x, y, theta = _pose(pose)
        if self._t0 is None:
            self._t0 = self._t
            self._knots = (self._knots[0], self._advance(self._knots[0]))
        if self.done:
            self._v = 0.0
            return 0.0, 0.0
        pace, turn = self._processes(self._t - self._t0)
        w, h = self.arena
        hx, hy = math.cos(theta), math.sin(theta)
        wall = min(x, w - x, y, h - y)
        blend = _clamp(1.0 - wall / self.margin, 0.0, 1.0)
        error = wrap_angle(math.atan2(h / 2 - y, w / 2 - x) - theta)
        if blend == 0.0:
            self._side = 0.0
        elif self._side == 0.0:  # entering the margin: commit to a way of turning back
            far = abs(error) > math.pi / 2 and self._w != 0.0
            self._side = math.copysign(1.0, self._w if far else error)
        if abs(error) > math.pi / 2 and error * self._side < 0:  # the committed way round
            error += math.copysign(2.0 * math.pi, self._side)
        steer = _clamp(self.STEER_GAIN * error, -self.MAX_TURN, self.MAX_TURN)
        turn = (1.0 - blend) * turn + blend * steer
        for gap, outward in ((x, -hx), (w - x, hx), (y, -hy), (h - y, hy)):
            if outward > 0.0:  # closing on this wall at no more than speed·gap/margin
                pace = min(pace, self.speed * max(gap, 0.0) / (self.margin * outward))
        self._v = min(max(pace, 0.0), self._v + self.accel * dt)
        self._w = _clamp(turn, self._w - self.TURN_ACCEL * dt, self._w + self.TURN_ACCEL * dt)
        return self._v, self._w

    def _processes(self, elapsed: float) -> tuple[float, float]:
        """Speed and turn rate at ``elapsed`` seconds, advancing the grid as needed."""
        while elapsed >= (self._k + 1) * self.noise_dt:
            self._k += 1
            self._knots = (self._knots[1], self._advance(self._knots[1]))
        frac = min(elapsed / self.noise_dt - self._k, 1.0)
        (v0, w0), (v1, w1) = self._knots
        return v0 + frac * (v1 - v0), w0 + frac * (w1 - w0)

    def _advance(self, state: tuple[float, float]) -> tuple[float, float]:
        """One exact Ornstein–Uhlenbeck step of ``noise_dt``; draws two normals, speed then turn."""
        zv, zw = self._rng.standard_normal(2)
        dv = math.exp(-self.noise_dt / self.speed_tau)
        dw = math.exp(-self.noise_dt / self.turn_tau)
        v = self.speed + (state[0] - self.speed) * dv + self.speed_sigma * math.sqrt(1.0 - dv * dv) * zv
        w = state[1] * dw + self.turn_sigma * math.sqrt(1.0 - dw * dw) * zw
        return v, w


class Scripted:
    """Piecewise-constant twists over explicit time intervals, in simulation time.

    Args:
        segments: ``(t_start, t_end, v, omega)`` each, in time order and not
            overlapping; each holds on ``[t_start, t_end)``. Between segments,
            and after the last, the command is ``(0, 0)``.
    """

    def __init__(self, segments: Sequence[Sequence[float]]) -> None:
        rows = np.asarray(segments, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 4 or len(rows) == 0:
            raise ValueError("segments must be a non-empty list of (t_start, t_end, v, omega)")
        if not np.all(np.isfinite(rows)):
            raise ValueError("segments must be finite")
        if np.any(rows[:, 1] <= rows[:, 0]):
            raise ValueError("every segment must end after it starts")
        if np.any(rows[1:, 0] < rows[:-1, 1]):
            raise ValueError("segments must be in time order and must not overlap")
        self.segments = rows
        self.end = float(rows[-1, 1])
        self._t: float | None = None

    @property
    def done(self) -> bool:
        """Asked at or after the last segment's end."""
        return self._t is not None and self._t >= self.end

    def command(
        self,
        t: float,
        pose: NDArray[np.float64],
        slot: tuple[float, float] = (0.0, 0.0),
        driver: int | None = None,
    ) -> tuple[float, float]:
        """The segment's ``(v, omega)`` at ``t``; the pose, the slot and the driver are not used."""
        self._t = float(t)
        i = int(np.searchsorted(self.segments[:, 0], self._t, side="right")) - 1
        if i < 0 or self._t >= self.segments[i, 1]:
            return 0.0, 0.0
        return float(self.segments[i, 2]), float(self.segments[i, 3])


_FOLLOW = {"speed", "lookahead", "accel", "tolerance", "max_curvature"}
_WALK = {"speed", "turn_sigma", "margin", "speed_sigma", "speed_tau", "turn_tau", "accel", "noise_dt"}
_KINDS: dict[str, tuple[set[str], set[str]]] = {  # kind: (required, optional) params
    "route": ({"waypoints"}, _FOLLOW),
    "pattern": ({"name", "size", "origin"}, {"heading", "samples"} | _FOLLOW),
    "random_walk": (set(), _WALK | {"duration"}),
    "scripted": ({"segments"}, set()),
}


def make_motion(
    kind: str, params: Mapping[str, object], rng: np.random.Generator, arena: tuple[float, float]
) -> MotionSource:
    """Build a leader's motion source from a scenario's ``kind`` and ``params``.

    Kinds: ``route`` (:class:`RouteFollower`), ``pattern`` (:func:`pattern_route`
    followed by a :class:`RouteFollower`), ``random_walk`` (:class:`RandomWalker`
    in ``arena``, drawing from ``rng``) and ``scripted`` (:class:`Scripted`).
    Routes must lie inside the arena.

    >>> src = make_motion("scripted", {"segments": [[0, 1, 0.3, 0.0]]}, np.random.default_rng(0), (5, 5))
    >>> src.command(0.5, np.zeros(3))
    (0.3, 0.0)

    Raises:
        ValueError: naming the kind or the key, for an unknown kind, an unknown
            or missing parameter, a bad value, or a route that leaves the arena.
    """
    if kind not in _KINDS:
        raise ValueError(f"unknown motion kind {kind!r}; known: {', '.join(_KINDS)}")
    required, optional = _KINDS[kind]
    unknown = sorted(set(params) - required - optional)
    if unknown:
        allowed = ", ".join(sorted(required | optional))
        raise ValueError(f"motion {kind!r}: unknown parameter {unknown[0]!r}; allowed: {allowed}")
    missing = sorted(required - set(params))
    if missing:
        raise ValueError(f"motion {kind!r}: missing parameter {missing[0]!r}")
    p = dict(params)
    if kind == "random_walk":
        return RandomWalker(rng, arena=arena, **p)
    if kind == "scripted":
        return Scripted(p["segments"])
    if kind == "pattern":
        shape = {key: p.pop(key) for key in ("name", "size", "origin", "heading", "samples") if key in p}
        p["waypoints"] = pattern_route(**shape)
    follower = RouteFollower(**p)
    w, h = _arena(arena)
    pts = follower.waypoints
    if np.any(pts < 0.0) or np.any(pts[:, 0] > w) or np.any(pts[:, 1] > h):
        raise ValueError(f"motion {kind!r}: the route leaves the arena [0, {w}] × [0, {h}]")
    return follower


def _diameter(pts: NDArray[np.float64]) -> float:
    """Largest distance between two points, over the convex hull's vertices."""
    from scipy.spatial import ConvexHull, QhullError  # 0.7 s to import: only for a pattern's route

    try:
        pts = pts[ConvexHull(pts).vertices]
    except QhullError:  # collinear: one end is the point farthest from any point
        end = pts[np.argmax(np.hypot(*(pts - pts[0]).T))]
        return float(np.hypot(*(pts - end).T).max())
    d = pts[:, None] - pts[None]
    return float(np.hypot(d[..., 0], d[..., 1]).max())


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _step(last: float | None, t: float) -> float:
    t = checks.number("t", t)
    if last is not None and t < last:
        raise ValueError(f"time went backwards: {t} after {last}")
    return 0.0 if last is None else t - last


def _pose(pose: ArrayLike) -> tuple[float, float, float]:
    if isinstance(pose, np.ndarray) and pose.dtype == np.float64 and pose.shape == (3,):
        x, y, theta = pose.tolist()  # the usual case, already floats (cheaper than numpy scalars)
    else:
        values = pose.tolist() if isinstance(pose, np.ndarray) else pose
        try:
            x, y, theta = (float(v) for v in values)
        except (TypeError, ValueError):
            raise ValueError(f"pose must be a finite (x, y, theta), got {pose!r}") from None
    if not math.isfinite(x + y + theta):
        raise ValueError(f"pose must be a finite (x, y, theta), got {pose!r}")
    return x, y, theta


def _arena(arena: object) -> tuple[float, float]:
    if hasattr(arena, "width") and hasattr(arena, "height"):  # a swarm.sim.world.Arena
        arena = (arena.width, arena.height)
    try:
        w, h = arena  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"arena must be (width, height), got {arena!r}") from None
    return checks.positive("arena width", w), checks.positive("arena height", h)
