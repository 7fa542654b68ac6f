"""The pymunk world: round robots on a friction floor, walls, obstacles, and collisions counted.

The view is top-down, so there is no gravity in the plane; the floor is modelled
the way pymunk's ``examples/tank.py`` does it. Each robot's dynamic body is tied to
a kinematic *control body* by a :class:`pymunk.PivotJoint` and a
:class:`pymunk.GearJoint`, both with ``max_bias = 0`` (they correct velocities,
never positions). Every step the robot's drive (:class:`swarm.sim.kinematics.Fleet`)
says what body twist its wheels deliver; the world gives that velocity to the
control body, and the joints pull the robot toward it with at most the force the
floor can supply: ``μ·m·g`` linearly and ``(2/3)·μ·m·g·r`` in torque (the Coulomb
friction of a disc pressing evenly on the floor). So the physics decides where a
robot goes: in free space it follows its wheels exactly, against a wall it stays
put while its wheels turn, and a heavier robot pushes a lighter one aside.

Everything per robot is done for all robots at once: the control velocities are
written and the poses read with :mod:`pymunk.batch`, one call each per step, and
the state is kept as numpy arrays, one row per robot.

Example:
    >>> from swarm.sim.kinematics import DiffDriveLimits, Fleet
    >>> world = World(Arena(4.0, 3.0), [], [RobotBody()], [[1.0, 1.5, 0.0]], Fleet([DiffDriveLimits()]))
    >>> for _ in range(300):  # 3 s at 0.5 m/s
    ...     world.step([0.5], [0.0])
    >>> np.round(world.pose, 4).tolist(), round(world.t, 6)
    ([[2.4375, 1.5, 0.0]], 3.0)

That is 1.44 m of wheel travel (0.25 s spent accelerating at 2 m/s²) less 2.5 mm:
pymunk moves bodies before it solves the joints, so a body follows its control
body one physics substep (here 5 ms) late.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as batch
from numpy.typing import ArrayLike, NDArray
from pymunk._chipmunk_cffi import ffi, lib

from agents.eightstar import STANDARD_GRAVITY
from comms import checks
from swarm.sim.kinematics import Fleet

ROBOT, WALL, OBSTACLE = 1, 2, 3
"""pymunk collision types of the three kinds of shape."""

KINDS = ("robot", "wall", "obstacle")
"""Collision kinds, as named in :attr:`World.collision_counts` and the event log."""

WALL_RADIUS = 0.05
"""m; half the thickness of the arena's walls, which lie just outside ``[0, w]×[0, h]``."""

CONTACT_FRICTION = 0.5
"""Coulomb friction between two shapes in contact (robot–robot, robot–wall), not the floor's."""

COLLISION_SLOP = 1e-3
"""m of overlap pymunk allows; its default, 0.1, is meant for pixels, not metres."""

Collision = tuple[float, int, int | None, str]
"""An event of the log: time (s), robot, the other robot or ``None``, kind."""


@dataclass(frozen=True)
class Arena:
    """The rectangle ``[0, width] × [0, height]`` (m), walled all round."""

    width: float
    height: float

    def __post_init__(self) -> None:
        checks.number("arena width", self.width), checks.number("arena height", self.height)
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f"arena width and height must be positive, got {self.width} × {self.height}")


@dataclass(frozen=True)
class CircleObstacle:
    """A fixed round obstacle centred on ``(x, y)`` (m)."""

    x: float
    y: float
    radius: float

    def __post_init__(self) -> None:
        checks.number("obstacle x", self.x), checks.number("obstacle y", self.y)
        checks.number("obstacle radius", self.radius)
        if not self.radius > 0:
            raise ValueError(f"obstacle radius must be positive, got {self.radius}")


@dataclass(frozen=True)
class PolygonObstacle:
    """A fixed convex polygon, vertices ``((x, y), ...)`` in metres, either winding.

    pymunk collides convex polygons only (it would silently take the convex hull
    of anything else), so a concave outline is refused; build it from convex parts.
    """

    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = tuple((float(x), float(y)) for x, y in self.vertices)
        object.__setattr__(self, "vertices", pts)
        if len(pts) < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {len(pts)}")
        p = np.array(pts)
        if not np.all(np.isfinite(p)):
            raise ValueError("polygon vertices must be finite")
        edge = np.roll(p, -1, axis=0) - p
        turn = edge[:, 0] * np.roll(edge[:, 1], -1) - edge[:, 1] * np.roll(edge[:, 0], -1)
        if not (np.all(turn > 0) or np.all(turn < 0)):
            raise ValueError(f"polygon must be convex with no repeated or collinear vertices: {pts}")


@dataclass(frozen=True)
class RobotBody:
    """A robot's physical body: a disc of ``radius`` (m) and ``mass`` (kg)."""

    radius: float = 0.2
    mass: float = 5.0

    def __post_init__(self) -> None:
        checks.number("robot radius", self.radius), checks.number("robot mass", self.mass)
        if not (self.radius > 0 and self.mass > 0):
            raise ValueError(f"robot radius and mass must be positive, got {self.radius}, {self.mass}")


Obstacle = CircleObstacle | PolygonObstacle

_READ = batch.BodyFields.ANGLE | batch.BodyFields.POSITION | batch.BodyFields.VELOCITY
_READ |= batch.BodyFields.ANGULAR_VELOCITY
_WRITE = batch.BodyFields.VELOCITY | batch.BodyFields.ANGULAR_VELOCITY


class World:
    """Robots driven by their fleet's limits through a pymunk space.

    Args:
        arena: the walled rectangle, or ``(width, height)``.
        obstacles: fixed circles and convex polygons.
        bodies: one :class:`RobotBody` per robot.
        start_poses: ``(n, 3)`` initial ``x, y, theta`` (m, m, rad); every robot must
            lie inside the arena and overlap nothing.
        fleet: the robots' drive limits, in the same order; the world owns it from
            now on and resets it (robots start at rest).
        dt: step length, s.
        substeps: physics steps per step (each ``dt / substeps``); commands are
            held over a step.
        friction: the floor's friction coefficient μ (rubber on concrete ≈ 0.8). It
            bounds how hard a robot can accelerate, brake, turn and push.

    Attributes:
        pose: ``(n, 3)`` ``x, y, theta`` after the last step. Theta is pymunk's body
            angle: continuous, not wrapped (it counts whole turns).
        velocity: ``(n, 3)`` world-frame ``vx, vy, omega`` after the last step.
        collision_counts: begin events so far per kind (``"robot"``, ``"wall"``,
            ``"obstacle"``); a robot–robot event counts once.
        robot_collision_counts: per kind, an ``(n,)`` array of events each robot
            took part in (a robot–robot event counts for both).
        space: the pymunk space, to draw or query. Add or remove no bodies: the
            bulk read and write rely on its body order (the step checks the count).
        robot_bodies: robot ``i``'s dynamic pymunk body at index ``i``, to draw or
            inspect; moving one by hand bypasses the floor (and the next step
            still starts from the state the last one read).

    The state arrays are updated in place each step; copy them to keep a history.
    """

    def __init__(
        self,
        arena: Arena | tuple[float, float],
        obstacles: Sequence[Obstacle],
        bodies: Sequence[RobotBody],
        start_poses: ArrayLike,
        fleet: Fleet,
        dt: float = 0.01,
        substeps: int = 2,
        friction: float = 0.8,
    ) -> None:
        self.arena = arena if isinstance(arena, Arena) else Arena(*arena)
        self.obstacles = tuple(obstacles)
        self.bodies = tuple(bodies)
        poses = np.array(start_poses, dtype=np.float64)
        n = len(self.bodies)
        if poses.shape != (n, 3):
            raise ValueError(f"start_poses must have shape ({n}, 3) for {n} bodies, got {poses.shape}")
        if fleet.n != n:
            raise ValueError(f"the fleet has {fleet.n} robots but there are {n} bodies")
        if not np.all(np.isfinite(poses)):
            raise ValueError("start_poses must be finite")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer, got {substeps}")
        if not (math.isfinite(friction) and friction > 0):
            raise ValueError(f"friction must be positive and finite (robots drive by it), got {friction}")
        from swarm.sim import kernels  # numba only where the world is simulated (see kinematics)

        self._kernels = kernels
        self.fleet = fleet
        self.fleet.reset()
        self.dt = float(dt)
        self.substeps = substeps
        self.friction = float(friction)
        self._steps = 0
        self._event_time = 0.0

        self.space = pymunk.Space()  # no gravity in a top-down view; sleeping stays off
        self.space.collision_slop = COLLISION_SLOP
        self._add_walls()
        for k, obstacle in enumerate(self.obstacles):
            self._add_obstacle(k, obstacle)
        robots, controls = self._add_robots(poses)
        self.robot_bodies = tuple(robots)
        self._check_placement()

        for kind, other in zip(KINDS, (ROBOT, WALL, OBSTACLE), strict=True):
            self.space.on_collision(ROBOT, other, begin=self._begin, data=kind)
        self.collision_counts = dict.fromkeys(KINDS, 0)
        self.robot_collision_counts = {kind: np.zeros(n, dtype=np.int64) for kind in KINDS}
        self._events: list[Collision] = []

        # The bulk calls walk the bodies in pymunk's own order; check it is ours
        # (robots, then their control bodies, then the static body) once, here.
        ids = batch.Buffer()
        batch.get_space_bodies(self.space, batch.BodyFields.BODY_ID, ids)
        order = np.frombuffer(ids.int_buf(), dtype=np.uintp).tolist()
        expected = [b.id for b in robots] + [b.id for b in controls] + [self.space.static_body.id]
        if order != expected:
            raise RuntimeError("pymunk's body order is not robots, controls, static; the bulk API changed")
        layout = batch.get_body_layout(_READ)
        self._columns = np.array([layout[f][0] + i for f, size in _fields(layout) for i in range(size)])
        self._write_rows = np.zeros((len(order), batch.get_body_layout(_WRITE).float_stride))
        self._bulk = _BulkIO(self.space, len(order), layout.float_stride, self._write_rows)
        self._state = np.zeros((len(order), 6))  # every body's x, y, angle, vx, vy, omega, as last read
        self.pose = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self._twist = np.zeros((n, 2))  # v, omega the drives delivered in the last step
        self._read()

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.bodies)

    @property
    def drive_twist(self) -> NDArray[np.float64]:
        """``(n, 2)`` ``v, omega`` the drives delivered in the last step: what the wheels did,
        whether or not the robot moved (:meth:`Fleet.drive`'s table, a new one every step:
        the wheel odometry reads it every step, and it never changes once made)."""
        return self._twist

    @property
    def t(self) -> float:
        """Simulated time, s (step count × dt, so it does not drift)."""
        return self._steps * self.dt

    def step(self, cmd_v: ArrayLike, cmd_omega: ArrayLike) -> None:
        """Advance the world by ``dt``, every robot trying to drive at its commanded twist.

        The fleet turns the commands into what each drive delivers; each control body
        gets that twist for the whole step, moving along the chord of the arc the twist
        traces (speed ``v·sinc(omega·dt/2)``), the motion that
        :func:`swarm.sim.kinematics.unicycle_step` integrates exactly. pymunk moves bodies
        before it solves the joints, so a new velocity acts one substep ``h`` late, from
        ``h`` into this step to ``h`` into the next; the chord points along the heading
        the body has halfway through that window, ``theta + h·omega_now + dt·omega/2``.
        A robot that nothing hinders thus traces the kinematic path exactly, one
        substep behind (had it used the heading at the start of the step, the whole
        path would turn by ``h·omega``, and drift from the kinematics for ever).

        Args:
            cmd_v: desired forward speed per robot, m/s, ``(n,)`` or a scalar.
            cmd_omega: desired yaw rate per robot, rad/s, ``(n,)`` or a scalar.
        """
        self._twist = self.fleet.drive(cmd_v, cmd_omega, self.dt)
        self.advance(self._twist[:, 0], self._twist[:, 1])

    def advance(self, v: NDArray[np.float64], omega: NDArray[np.float64]) -> None:
        """The physics of :meth:`step` alone: the control bodies at twists ``(v, omega)`` for ``dt``.

        One bulk write of velocities, the substeps, one bulk read of the state:
        what any pymunk world of these bodies must pay, whatever drives them (the
        floor ``swarm bench sim`` measures).
        """
        h = self.dt / self.substeps
        # From the state the last step read: nothing moved the bodies since.
        self._kernels.control_velocities(self.dt, h, v, omega, self._state, self._write_rows)
        self._bulk.write()
        for k in range(self.substeps):
            self._event_time = (self._steps + (k + 1) / self.substeps) * self.dt
            self._bulk.step(h)
        self._steps += 1
        self._read()

    def drain_collisions(self) -> list[Collision]:
        """Return the collision events since the last drain, oldest first, and forget them.

        Each is ``(t, a, b, kind)``: the end of the physics substep in which the two
        shapes began touching, the robot, the other robot (``a < b``) or ``None`` for
        a wall or obstacle, and the kind. A robot touching a wall corner touches two
        wall segments: two events. pymunk keeps a contact for a few substeps after the
        shapes part, so a robot resting against a wall is one event, not many.
        """
        events, self._events = self._events, []
        return events

    def _read(self) -> None:
        """Every body's state in one bulk read: :attr:`pose`, :attr:`velocity`, all the next step needs."""
        self._kernels.read_bodies(self._bulk.read(), self._columns, self._state, self.pose, self.velocity)

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, kind: str) -> None:
        a, b = arbiter.shapes
        i = self._robot_of[a]
        j = self._robot_of[b] if kind == "robot" else None
        if j is not None and j < i:
            i, j = j, i
        self._events.append((self._event_time, i, j, kind))
        self.collision_counts[kind] += 1
        self.robot_collision_counts[kind][i] += 1
        if j is not None:
            self.robot_collision_counts[kind][j] += 1

    def _add_walls(self) -> None:
        w, h, r = self.arena.width, self.arena.height, WALL_RADIUS
        corners = [(-r, -r), (w + r, -r), (w + r, h + r), (-r, h + r)]
        self._walls = []
        for k in range(4):
            wall = pymunk.Segment(self.space.static_body, corners[k], corners[(k + 1) % 4], r)
            wall.collision_type = WALL
            wall.friction = CONTACT_FRICTION
            self._walls.append(wall)
        self.space.add(*self._walls)

    def _add_obstacle(self, k: int, obstacle: Obstacle) -> None:
        body = self.space.static_body
        if isinstance(obstacle, CircleObstacle):
            shape: pymunk.Shape = pymunk.Circle(body, obstacle.radius, (obstacle.x, obstacle.y))
        elif isinstance(obstacle, PolygonObstacle):
            shape = pymunk.Poly(body, obstacle.vertices)
        else:
            raise TypeError(f"obstacle {k}: expected CircleObstacle or PolygonObstacle, got {obstacle!r}")
        shape.collision_type = OBSTACLE
        shape.friction = CONTACT_FRICTION
        self.space.add(shape)

    def _add_robots(self, poses: NDArray[np.float64]) -> tuple[list[pymunk.Body], list[pymunk.Body]]:
        """Add the robots, then their control bodies and joints (one loop, at construction only)."""
        w, h = self.arena.width, self.arena.height
        g = STANDARD_GRAVITY
        robots, controls = [], []
        self._robot_of: dict[pymunk.Shape, int] = {}
        for i, (spec, (x, y, theta)) in enumerate(zip(self.bodies, poses, strict=True)):
            if not isinstance(spec, RobotBody):
                raise TypeError(f"robot {i}: expected RobotBody, got {spec!r}")
            r = spec.radius
            if not (r <= x <= w - r and r <= y <= h - r):
                raise ValueError(f"robot {i} at ({x}, {y}) with radius {r} is not inside the {w} × {h} arena")
            body = pymunk.Body(spec.mass, pymunk.moment_for_circle(spec.mass, 0.0, r))
            body.position = (x, y)
            body.angle = theta
            shape = pymunk.Circle(body, r)
            shape.collision_type = ROBOT
            shape.friction = CONTACT_FRICTION
            self.space.add(body, shape)
            self._robot_of[shape] = i
            robots.append(body)
        for spec, body in zip(self.bodies, robots, strict=True):
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            control.position = body.position
            control.angle = body.angle
            pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
            pivot.max_bias = 0.0  # match velocities only, never pull positions together
            pivot.max_force = self.friction * spec.mass * g
            gear = pymunk.GearJoint(control, body, 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = self.friction * spec.mass * g * spec.radius * 2.0 / 3.0
            self.space.add(control, pivot, gear)
            controls.append(control)
        return robots, controls

    def _check_placement(self) -> None:
        """Refuse start poses that overlap: pymunk would push them apart violently."""
        for shape, i in self._robot_of.items():
            for hit in self.space.shape_query(shape):
                if hit.shape in self._robot_of:
                    what = f"robot {self._robot_of[hit.shape]}"
                elif hit.shape.collision_type == WALL:
                    what = "a wall"
                else:
                    what = "an obstacle"
                raise ValueError(f"robot {i} starts overlapping {what}")


class _BulkIO:
    """One bulk write of every body's velocity, the physics substeps, and one bulk read of every
    body's state, as pymunk.batch and pymunk's Space.step do them.

    ``pymunk.batch.set_space_bodies`` and ``get_space_bodies`` build a request and
    look up pymunk's C iterator on every call, 3–4 µs each in Python: four times
    what the C loop over ten bodies costs, and then the read's buffer is wrapped
    again. Here the two requests are built once, from the same fields and buffers,
    and each step calls the same C function pymunk.batch calls. Likewise a substep
    is the C call ``Space.step`` makes (:meth:`step`), without its Python around it
    (0.7 µs a call, as much as chipmunk's own substep of ten free bodies). That
    reaches into pymunk 7's cffi layer (``pymunk._chipmunk_cffi``, ``Space._space``, a
    ``Buffer``'s arrays, the space's lock and deferred work), all in this class: a
    pymunk that changes them fails the world's tests at once.

    Args:
        space: the world's space; its bodies must not change from now on.
        records: how many bodies it holds.
        stride: floats per body in a read (:data:`_READ`'s layout).
        velocities: ``(records, 3)`` the velocities to write, filled in place before :meth:`write`.
    """

    def __init__(
        self, space: pymunk.Space, records: int, stride: int, velocities: NDArray[np.float64]
    ) -> None:
        self._pymunk_space = space
        self._space = space._space
        self._write_buffer = batch.Buffer()
        self._write_buffer.set_float_buf(velocities)  # a view: the caller fills it in place
        self._write_floats = velocities.size
        self._write_request = self._request(_WRITE, self._write_buffer)
        self._read_buffer = batch.Buffer()
        self._read_request = self._request(_READ, self._read_buffer)
        self._set = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
        self._get = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
        self._read_floats = records * stride
        batch.get_space_bodies(space, _READ, self._read_buffer)  # sizes pymunk's read array once
        self._read_array = self._read_buffer._float_arr
        self._read_address = self._read_array.arr  # where pymunk keeps it while the bodies stay
        self._state = np.frombuffer(self._read_buffer.float_buf(), dtype=np.float64)

    @staticmethod
    def _request(fields: batch.BodyFields, buffer: batch.Buffer) -> object:
        request = ffi.new("pmBatchedData *")
        request.fields = fields.value
        request.floatArray = buffer._float_arr
        request.intArray = buffer._int_arr
        return request

    def write(self) -> None:
        """Give every body its row of the velocities (pymunk.batch.set_space_bodies)."""
        floats = self._write_buffer._float_arr
        floats.num = 0  # the C iterator reads from the start
        lib.cpSpaceEachBody(self._space, self._set, self._write_request)
        floats.num = self._write_floats

    def step(self, h: float) -> None:
        """One physics substep of ``h`` seconds: pymunk's ``Space.step``, its C call alone.

        ``Space.step`` locks the space around ``cpSpaceStep`` (a shape added or removed in a
        collision callback waits), then does what waited and runs the post-step callbacks, and
        first asserts that bodies added since its last call have a mass and a moment. The
        world adds nothing after it is built, nothing of it schedules work, and its robots'
        masses and moments are positive (:class:`RobotBody`): so the lock is kept, and
        anything found waiting after the substep is refused, as the bulk read refuses bodies
        added or removed.
        """
        space = self._pymunk_space
        space._locked = True
        try:
            lib.cpSpaceStep(self._space, h)
        finally:
            space._locked = False
        if space._add_later or space._remove_later or space._post_step_callbacks:
            raise RuntimeError("World.space was changed during a step; the world's substeps do not allow it")

    def read(self) -> NDArray[np.float64]:
        """Every body's state, one record after another (pymunk.batch.get_space_bodies); pymunk's memory."""
        self._read_array.num = 0
        lib.cpSpaceEachBody(self._space, self._get, self._read_request)
        if self._read_array.num != self._read_floats or self._read_array.arr != self._read_address:
            raise RuntimeError("bodies were added to or removed from World.space; the bulk layout is broken")
        return self._state


def _fields(layout: batch.Layout) -> list[tuple[batch.BodyFields, int]]:
    """The read fields in the order :meth:`World._read` keeps them: position, angle, velocity, omega
    (a robot's row is then its pose and its velocity)."""
    order = (
        batch.BodyFields.POSITION,
        batch.BodyFields.ANGLE,
        batch.BodyFields.VELOCITY,
        batch.BodyFields.ANGULAR_VELOCITY,
    )
    return [(f, layout[f][1]) for f in order]
