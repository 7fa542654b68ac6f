"""The simulator's per-tick maths, compiled: plain loops over robots, one definition of each relation.

Every tick the simulator runs the same few relations on every robot: the drive
models and their limits, the IMU's sampling and digitising, wheel odometry,
the control bodies' velocities. As numpy calls on arrays of ten robots each
call cost 1–2 µs whatever its length, so a tick was a few hundred fixed costs;
here each stage is one call of a loop over robots compiled by numba, and the
arithmetic inside is written as it is on paper, one robot at a time.

Rules that keep the results those of the numpy code they replace, bit for bit:
no ``fastmath`` (no reassociation, no fused multiply-add), each expression in
the same order of operations, and only functions whose results do not depend
on who computes them (``+ − × ÷``, ``sqrt``, ``floor``, ``rint``, and ``sin``
and ``cos``, which numpy and numba both take from the C library). ``tan`` and
``atan`` are the exceptions: numpy has its own vectorised versions on CPUs with
AVX-512 that differ from the C library's in the last bit of some results (about
one in 200 for ``tan``, one in 700 for ``atan``), so on such a CPU a car's
steering and odometry can differ from the numpy code's by one unit in the last
place. The tests' numpy oracles take ``tan`` and ``atan`` from the C library, as
the kernels do, and then agree with them bit for bit.

The kernels have explicit signatures, so each is compiled once, when this
module is first imported (by the first fleet, IMU array, odometry or world of a
process; never by reading a scenario), and ``cache=True`` keeps the machine code
in ``__pycache__`` beside this file: later processes load it instead of compiling
again. Compiling them all took 7–10 s on the shared 2-core development machine,
once per checkout and after every edit of this file; loading them, with numba's
own start-up, about 1 s (docs/benchmarks.md, Compiled kernels).

The small relations are kept as functions of their own, doctested against
hand-computed answers; they are compiled into the kernels that call them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.types import boolean, float64, int64, void

F = float64[:]
"""A 1-d float64 array, any layout (the kernels also take views such as a column of a table)."""


@njit(cache=True)
def clip(x: float, low: float, high: float) -> float:
    """``x`` clipped into ``[low, high]``.

    >>> clip(2.0, -1.0, 1.0), clip(-2.0, -1.0, 1.0), clip(0.5, -1.0, 1.0)
    (1.0, -1.0, 0.5)
    """
    return min(max(x, low), high)


@njit(cache=True)
def toward(current: float, target: float, max_delta: float) -> float:
    """Move ``current`` toward ``target`` by at most ``max_delta``: a rate limit.

    The target clipped into ``current ± max_delta``: the target itself when it is in
    reach (``current + (target − current)`` could round past it), else the nearer end.

    >>> toward(0.0, 1.0, 0.02), toward(0.0, -0.01, 0.02), toward(1.0, 1.5, 0.02)
    (0.02, -0.01, 1.02)
    """
    return min(max(target, current - max_delta), current + max_delta)


@njit(cache=True)
def diff_drive_wheels(v: float, omega: float, track_width: float) -> tuple[float, float]:
    """The ``(left, right)`` wheel speeds of the body twist ``(v, omega)``: ``v ∓ omega·track/2``.

    >>> diff_drive_wheels(0.75, 5 / 3, 0.3)
    (0.5, 1.0)
    """
    half = 0.5 * omega * track_width
    return v - half, v + half


@njit(cache=True)
def diff_drive_twist(left: float, right: float, track_width: float) -> tuple[float, float]:
    """The body twist ``(v, omega)`` of wheel speeds ``(left, right)``; the inverse of the above.

    >>> v, omega = diff_drive_twist(-1.0, 1.0, 0.3)
    >>> v, round(omega, 4)
    (0.0, 6.6667)
    """
    return 0.5 * (left + right), (right - left) / track_width


@njit(cache=True)
def limit_wheels(
    left: float, right: float, target_left: float, target_right: float, max_speed: float, max_delta: float
) -> tuple[float, float]:
    """Move the wheel speeds toward their targets within a diff robot's limits; return the new speeds.

    Both limits scale the two wheels *together*, so the robot keeps the curvature it
    was asked for: first the target is scaled down until its faster wheel is at
    ``max_speed``; then the change is scaled down until its larger wheel change is
    ``max_delta``. (Clipping each wheel on its own would bend a commanded arc into a
    straight line while the robot accelerates, and clipping speed after the
    acceleration step could break the acceleration limit.) Both limits hold exactly:
    the result lies between two points inside the speed box.

    >>> limit_wheels(0.0, 0.0, 0.5, 2.0, 1.0, 0.1)  # the target scaled to (0.25, 1.0), the step to 0.1
    (0.025, 0.1)
    """
    scale = max_speed / max(max(abs(target_left), abs(target_right)), max_speed)
    delta_left = target_left * scale - left
    delta_right = target_right * scale - right
    shrink = max_delta / max(max(abs(delta_left), abs(delta_right)), max_delta)
    return left + delta_left * shrink, right + delta_right * shrink


@njit(cache=True)
def ackermann_steer(v: float, omega: float, wheelbase: float) -> float:
    """The steering angle ``atan(wheelbase·omega/v)`` that gives the twist's curvature.

    Reversing (``v < 0``) flips the sign, as in a real car. Undefined at ``v = 0``:
    a car holds its previous target there (:data:`swarm.sim.kinematics.STEER_HOLD_SPEED`).

    >>> round(ackermann_steer(1.0, 2.0, 0.5), 6), round(ackermann_steer(-1.0, 2.0, 0.5), 6)
    (0.785398, -0.785398)
    """
    return math.atan(wheelbase * omega / v)


@njit(cache=True)
def ackermann_yaw_rate(speed: float, steer: float, wheelbase: float) -> float:
    """The yaw rate ``speed·tan(steer)/wheelbase`` of a bicycle-model car, rad/s.

    >>> round(ackermann_yaw_rate(1.0, math.pi / 4, 0.5), 12)  # 45°: tan = 1
    2.0
    """
    return speed * math.tan(steer) / wheelbase


@njit(
    void(
        *(float64, float64, F, F, boolean[:], F, F, F, F, F, F, F, F, F),  # dt, hold speed, commands, limits
        *(float64[:, :], F, F, F, float64[:, :]),  # state: wheels, speed, steer, steer target; the twists
    ),
    cache=True,
)
def drive_step(
    dt: float,
    hold_speed: float,
    cmd_v: np.ndarray,
    cmd_omega: np.ndarray,
    is_car: np.ndarray,
    track_width: np.ndarray,
    max_wheel_speed: np.ndarray,
    max_wheel_accel: np.ndarray,
    wheelbase: np.ndarray,
    max_steer: np.ndarray,
    max_steer_rate: np.ndarray,
    min_speed: np.ndarray,
    max_speed: np.ndarray,
    max_accel: np.ndarray,
    wheels: np.ndarray,
    speed: np.ndarray,
    steer: np.ndarray,
    steer_target: np.ndarray,
    out: np.ndarray,
) -> None:
    """Advance every robot's actuators by ``dt`` toward its commanded twist; write the twists delivered
    (row ``i`` of ``out``: ``v, omega``, the table the world and the odometry read).

    A diff drive moves its wheels (row ``i`` of ``wheels``: left, right) by
    :func:`limit_wheels`. A car steers toward :func:`ackermann_steer` (its target held
    while ``|v| ≤ hold_speed``), clipped to ``±max_steer`` and rate-limited,
    changes ``speed`` within ``max_accel`` inside ``[min_speed, max_speed]``, and turns at
    :func:`ackermann_yaw_rate`. The state arrays are updated in place; each robot uses
    the parameters and state of its own kind only.
    """
    n = cmd_v.size
    for i in range(n):
        if not (math.isfinite(cmd_v[i]) and math.isfinite(cmd_omega[i])):
            raise ValueError("cmd_v and cmd_omega must be finite")
    for i in range(n):
        v, omega = cmd_v[i], cmd_omega[i]
        if is_car[i]:
            if abs(v) > hold_speed:
                steer_target[i] = clip(ackermann_steer(v, omega, wheelbase[i]), -max_steer[i], max_steer[i])
            steer[i] = toward(steer[i], steer_target[i], max_steer_rate[i] * dt)
            speed[i] = toward(speed[i], clip(v, min_speed[i], max_speed[i]), max_accel[i] * dt)
            out[i, 0] = speed[i]
            out[i, 1] = ackermann_yaw_rate(speed[i], steer[i], wheelbase[i])
        else:
            target_left, target_right = diff_drive_wheels(v, omega, track_width[i])
            max_delta = max_wheel_accel[i] * dt
            left, right = limit_wheels(
                wheels[i, 0], wheels[i, 1], target_left, target_right, max_wheel_speed[i], max_delta
            )
            wheels[i, 0], wheels[i, 1] = left, right
            out[i, 0], out[i, 1] = diff_drive_twist(left, right, track_width[i])


@njit(cache=True)
def sinc(x: float) -> float:
    """``sin(πx)/(πx)``, 1 at 0: numpy's ``np.sinc``, written as numpy writes it.

    >>> sinc(0.0), sinc(1.0) < 1e-15, round(sinc(0.5), 12) == round(2 / math.pi, 12)
    (1.0, True, True)
    """
    y = math.pi * x
    if y == 0.0:
        y = 2.220446049250313e-16  # numpy's: float64's eps instead of 0
    return math.sin(y) / y


@njit(cache=True)
def unicycle(
    x: float, y: float, theta: float, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """Advance the pose ``(x, y, theta)`` by the constant twist ``(v, omega)`` for ``dt``, exactly.

    A constant twist traces a circular arc; its chord has length
    ``v·dt·sinc(omega·dt/2)`` and points along the mean heading ``theta + omega·dt/2``.
    Written with :func:`sinc` there is no special case for ``omega = 0`` and no loss of
    precision near it. Theta is not wrapped.

    >>> unicycle(0.0, 0.0, 0.0, 1.0, 0.0, 2.0)
    (2.0, 0.0, 0.0)
    """
    turn = omega * dt
    chord = v * dt * sinc(turn / (2.0 * math.pi))
    mid = theta + 0.5 * turn
    return x + chord * math.cos(mid), y + chord * math.sin(mid), theta + turn


@njit(cache=True)
def digitise(x: float, full_scale: float, bits: float, quantise: bool) -> float:
    """Saturate ``x`` to a signed ``bits``-bit ADC over ``±full_scale``; round it to a code if ``quantise``.

    Codes run from ``-2**(bits-1)`` to ``2**(bits-1) - 1``, as a two's-complement
    register does, so positive saturation is one LSB below full scale; unquantised,
    the reading only saturates at ``±full_scale``.

    >>> lsb = 1.0 / 2**15  # full scale 1, 16 bits
    >>> digitise(0.6 * lsb, 1.0, 16, True) / lsb, digitise(3.0, 1.0, 16, True) / lsb
    (1.0, 32767.0)
    >>> digitise(3.0, 1.0, 16, False), digitise(-3.0, 1.0, 16, True)
    (1.0, -1.0)
    """
    if not quantise:
        return min(max(x, -full_scale), full_scale)
    half = 2.0 ** (bits - 1.0)
    lsb = full_scale / half
    return min(max(np.rint(x / lsb), -half), half - 1.0) * lsb


TWO_PI = 2.0 * math.pi


(PERIOD, ACCEL_SIGMA, GYRO_SIGMA, ACCEL_WALK, GYRO_WALK, GYRO_ON) = range(6)
(QUANTISE, ACCEL_RANGE, ACCEL_BITS, GYRO_RANGE, GYRO_BITS) = range(6, 11)
"""The columns of :func:`imu_sample`'s ``config``, a row per robot: its sample period, its white
noises' and bias walks' sigmas, whether it has a gyro and quantises (1 or 0), and its ranges and
bits."""

(T_REF, VX_REF, VY_REF, H_REF, W_REF) = range(5)
(ACCEL_BIAS_X, ACCEL_BIAS_Y, GYRO_BIAS, NEXT_TIME, DUE_TIME) = range(5, 10)
"""The columns of :func:`imu_sample`'s ``state``, a row per robot: when it last sampled and its
velocity, heading and yaw rate then, its biases now, and when it samples next and counts as due."""


@njit(
    float64(
        *(float64, float64, float64, int64[:], float64[:, :], F, F, float64[:, :]),  # t, t0, slack, due, …
        *(float64[:, :], float64[:, :], int64[:]),  # configuration, state, next sample indices
        *(float64[:, :], F, float64[:, :], F),  # readings
    ),
    cache=True,
)
def imu_sample(
    t: float,
    t0: float,
    slack: float,
    due: np.ndarray,
    velocity: np.ndarray,
    heading: np.ndarray,
    omega: np.ndarray,
    z: np.ndarray,
    config: np.ndarray,
    state: np.ndarray,
    next_index: np.ndarray,
    accel: np.ndarray,
    gyro: np.ndarray,
    true_accel: np.ndarray,
    true_gyro: np.ndarray,
) -> float:
    """Sample the IMUs of the robots ``due`` at time ``t``; return the soonest next sample time.

    Row ``k`` of the readings is robot ``due[k]``, which uses row ``k`` of ``z``, its
    standard normal draws (accel noise x, y; gyro noise; accel walk x, y; gyro walk).
    The accelerometer reads the mean acceleration since the robot's last sample,
    ``(v − v_ref)/(t − t_ref)``, rotated into the body frame by ``−heading``; the gyro
    the mean rate, its heading change taken on the branch nearest the trapezoidal
    integral of ``omega`` (so a wrapped heading reads as well as an unwrapped one).
    Each bias walks by ``walk·√(t − t_ref)``; white noise is added, and the reading
    saturated and digitised (:func:`digitise`). The robots' references and next sample
    times ``t0 + k·period`` are updated in place; a robot is due from ``slack`` seconds
    before its sample time (sums of time steps round). ``config`` (columns
    :data:`PERIOD` … :data:`GYRO_BITS`) and ``state`` (:data:`T_REF` … :data:`DUE_TIME`)
    are two tables, not nineteen arrays, since every array a compiled function is handed
    costs its call a little.
    """
    for i in range(heading.size):
        finite = math.isfinite(velocity[i, 0]) and math.isfinite(velocity[i, 1])
        if not (finite and math.isfinite(heading[i]) and math.isfinite(omega[i])):
            raise ValueError("velocity_world, heading and omega must be finite")
    for k in range(due.size):
        i = due[k]
        dt = t - state[i, T_REF]
        ax = (velocity[i, 0] - state[i, VX_REF]) / dt  # world frame
        ay = (velocity[i, 1] - state[i, VY_REF]) / dt
        c, s = math.cos(heading[i]), math.sin(heading[i])
        true_accel[k, 0] = c * ax + s * ay  # rotated by −heading
        true_accel[k, 1] = c * ay - s * ax
        turned = heading[i] - state[i, H_REF]
        integral = 0.5 * (omega[i] + state[i, W_REF]) * dt
        turned -= TWO_PI * np.rint((turned - integral) / TWO_PI)
        true_gyro[k] = turned / dt

        root = math.sqrt(dt)
        walk = config[i, ACCEL_WALK]
        state[i, ACCEL_BIAS_X] += z[k, 3] * (walk * root)
        state[i, ACCEL_BIAS_Y] += z[k, 4] * (walk * root)
        state[i, GYRO_BIAS] += z[k, 5] * config[i, GYRO_WALK] * root
        quantise = config[i, QUANTISE] != 0.0
        for axis in range(2):
            bias = state[i, ACCEL_BIAS_X + axis]
            measured = true_accel[k, axis] + bias + z[k, axis] * config[i, ACCEL_SIGMA]
            accel[k, axis] = digitise(measured, config[i, ACCEL_RANGE], config[i, ACCEL_BITS], quantise)
        measured = true_gyro[k] + state[i, GYRO_BIAS] + z[k, 2] * config[i, GYRO_SIGMA]
        if config[i, GYRO_ON] != 0.0:
            gyro[k] = digitise(measured, config[i, GYRO_RANGE], config[i, GYRO_BITS], quantise)
        else:
            gyro[k] = np.nan

        state[i, T_REF] = t
        state[i, VX_REF], state[i, VY_REF] = velocity[i, 0], velocity[i, 1]
        state[i, H_REF], state[i, W_REF] = heading[i], omega[i]
        period = config[i, PERIOD]
        next_index[i] = math.floor((t - t0 + slack) / period) + 1
        state[i, NEXT_TIME] = t0 + next_index[i] * period
        state[i, DUE_TIME] = state[i, NEXT_TIME] - slack
    soonest = math.inf
    for i in range(state.shape[0]):
        soonest = min(soonest, state[i, NEXT_TIME])
    return soonest


@njit(cache=True)
def count_ticks(travel: float, read: float, tick: float) -> float:
    """What counting whole encoder ticks adds to the increment ``read`` of a wheel's running ``travel``.

    Ticks are counted over the whole run (``floor(travel / tick)``), so the
    quantisation error of the total is always under one tick.

    >>> count_ticks(0.0, 0.3, 1.0), count_ticks(0.9, 0.3, 1.0)  # no tick passed; one passed
    (-0.3, 0.7)
    """
    before = math.floor(travel / tick)
    after = math.floor((travel + read) / tick)
    return (after - before) * tick - read


@njit(cache=True)
def encoder(
    ground: float, z: float, gain: float, slip: float, tick: float, travel: float
) -> tuple[float, float]:
    """One encoder's reading of its wheel's ground travel ``ground`` this step: ``(error, reading)``.

    The wheel slips by a normal error of variance ``slip·|ground|`` (``z`` the standard
    normal draw); the encoder reads that travel times its ``gain`` (the nominal over the
    actual wheel radius) and, if ``tick > 0``, counts it in whole ticks of its running
    ``travel``. The error is the reading less ``ground``: an exact zero when there is no
    error of any kind.

    >>> encoder(0.5, 0.0, 1.0, 0.0, 0.0, 0.0)  # perfect
    (0.0, 0.5)
    >>> encoder(0.5, 0.0, 1.02, 0.0, 0.0, 0.0)[0] == 0.5 * (1.02 - 1.0)  # a wheel 2 % too small
    True
    """
    slipped = math.sqrt(slip * abs(ground)) * z
    reading = (ground + slipped) * gain
    error = ground * (gain - 1.0) + slipped * gain
    if tick > 0.0:
        error += count_ticks(travel, reading, tick)
    return error, reading


(TRACK, TRACK_RATIO, BASE, BASE_RATIO, GAIN_LEFT, GAIN_RIGHT) = range(6)
(SLIP, TICK, STEER_LSB, STEER_NOISE, STEER_BIAS) = range(6, 11)
"""The columns of :func:`odometry_step`'s ``model``, a row per robot: its true track width and wheelbase,
the ratios of what it believes to them, its encoders' gains (a car's rear axle in the left's), slip
variance and tick, and its steering sensor's resolution, noise and bias (what does not apply to its
kind is unused)."""

SPEED, YAW_RATE, D_FORWARD, D_THETA, STEER = range(5)
"""The rows of :func:`odometry_step`'s ``readings``, a column per robot."""


@njit(
    void(
        *(float64, float64, F, F, float64[:, :], boolean, F),  # dt, hold speed, twists, z, true steering
        *(boolean[:], float64[:, :]),  # the kinds, the geometry and the errors
        *(float64[:, :], F, float64[:, :]),  # state: encoder travel, the cars' steering, pose
        float64[:, :],  # readings
    ),
    cache=True,
)
def odometry_step(
    dt: float,
    hold_speed: float,
    v: np.ndarray,
    omega: np.ndarray,
    z: np.ndarray,
    steer_given: bool,
    given_steer: np.ndarray,
    is_car: np.ndarray,
    model: np.ndarray,
    travel: np.ndarray,
    true_steer: np.ndarray,
    pose: np.ndarray,
    readings: np.ndarray,
) -> None:
    """Advance every robot's odometry by one step of its wheels' true twist ``(v, omega)`` held for ``dt``.

    Each measured increment is the true one plus an error that is an exact zero when
    the robot's configuration has none, so a perfect odometer's pose is :func:`unicycle`
    of the true twists, bit for bit. A diff drive reads both wheels (:func:`encoder`;
    row ``i`` of ``travel`` and ``z``: left, right) and turns by their difference over
    the track it believes, ``track / track_ratio``. A car reads its rear axle (column 0;
    the left gain) and its steering sensor (bias, white noise ``z[i, 1]``, resolution
    ``steer_lsb``), and turns by ``d·tan(steer)`` over the wheelbase it believes; its
    true steering is ``given_steer`` if given, else :func:`ackermann_steer` of the twist,
    held while ``|v| ≤ hold_speed``. ``model`` holds each robot's geometry and errors
    (columns :data:`TRACK` … :data:`STEER_BIAS`), ``readings`` what it reads (rows
    :data:`SPEED` … :data:`STEER`): two tables, not sixteen arrays, since every array
    a compiled function is handed costs its call a little.
    """
    n = v.size
    for i in range(n):
        if not (math.isfinite(v[i]) and math.isfinite(omega[i])):
            raise ValueError("v and omega must be finite")
        if steer_given and is_car[i] and not math.isfinite(given_steer[i]):
            raise ValueError("steer must be finite")
    for i in range(n):
        distance = v[i] * dt
        turn = omega[i] * dt
        slip, tick = model[i, SLIP], model[i, TICK]
        if is_car[i]:
            wheelbase = model[i, BASE]
            if steer_given:
                true_steer[i] = given_steer[i]
            elif abs(v[i]) > hold_speed:
                true_steer[i] = ackermann_steer(v[i], omega[i], wheelbase)
            err_d, reading = encoder(distance, z[i, 0], model[i, GAIN_LEFT], slip, tick, travel[i, 0])
            travel[i, 0] += reading
            sensed = true_steer[i] + model[i, STEER_BIAS] + model[i, STEER_NOISE] * z[i, 1]
            lsb = model[i, STEER_LSB]
            if lsb > 0.0:
                sensed = np.rint(sensed / lsb) * lsb
            believed = wheelbase / model[i, BASE_RATIO]
            # the heading change the sensors imply, less the true one
            implied = (distance + err_d) * math.tan(sensed) / believed
            err_turn = implied - distance * math.tan(true_steer[i]) / wheelbase
            readings[STEER, i] = sensed
        else:
            track, ratio = model[i, TRACK], model[i, TRACK_RATIO]
            lever = 0.5 * track
            err_left, read_left = encoder(
                distance + turn * -lever, z[i, 0], model[i, GAIN_LEFT], slip, tick, travel[i, 0]
            )
            err_right, read_right = encoder(
                distance + turn * lever, z[i, 1], model[i, GAIN_RIGHT], slip, tick, travel[i, 1]
            )
            travel[i, 0] += read_left
            travel[i, 1] += read_right
            err_d = 0.5 * (err_left + err_right)
            believed = track / ratio
            err_turn = turn * (ratio - 1.0) + (err_right - err_left) / believed
            readings[STEER, i] = np.nan
        d_forward = distance + err_d
        d_theta = turn + err_turn
        readings[D_FORWARD, i] = d_forward
        readings[D_THETA, i] = d_theta
        readings[SPEED, i] = v[i] + err_d / dt
        readings[YAW_RATE, i] = omega[i] + err_turn / dt
        x, y, theta = pose[i, 0], pose[i, 1], pose[i, 2]
        pose[i, 0], pose[i, 1], pose[i, 2] = unicycle(x, y, theta, d_forward, d_theta, 1.0)


@njit(void(float64, float64, F, F, float64[:, :], float64[:, :]), cache=True)
def control_velocities(
    dt: float, substep: float, v: np.ndarray, omega: np.ndarray, state: np.ndarray, velocities: np.ndarray
) -> None:
    """The velocities to write to every body of the world for a step of ``dt`` at twists ``(v, omega)``.

    ``state`` is every body's ``x, y, angle, vx, vy, omega`` as the last step read them
    (the ``n`` robots first, then their ``n`` control bodies, then the rest); row ``j`` of
    ``velocities`` is what body ``j`` gets, ``vx, vy, omega``. Every body keeps its
    velocity but robot ``i``'s control body, which moves along the chord of the arc the
    twist traces, at speed ``v·sin(h)/h`` with ``h = omega·dt/2``, pointing along the
    heading the robot has halfway through the window the new velocity acts in: pymunk
    solves the joints after it moves the bodies, so a velocity acts one ``substep``
    late, and the heading is ``angle + omega_now·substep + h`` (see
    :meth:`swarm.sim.world.World.step`).
    """
    n = v.size
    for j in range(state.shape[0]):
        velocities[j, 0], velocities[j, 1], velocities[j, 2] = state[j, 3], state[j, 4], state[j, 5]
    for i in range(n):
        half = omega[i] * (0.5 * dt)
        heading = state[i, 2] + state[i, 5] * substep + half
        speed = v[i] * (math.sin(half) / half if half != 0.0 else 1.0)
        velocities[n + i, 0] = speed * math.cos(heading)
        velocities[n + i, 1] = speed * math.sin(heading)
        velocities[n + i, 2] = omega[i]


@njit(void(float64[:], int64[:], float64[:, :], float64[:, :], float64[:, :]), cache=True)
def read_bodies(
    raw: np.ndarray, columns: np.ndarray, state: np.ndarray, pose: np.ndarray, velocity: np.ndarray
) -> None:
    """Unpack pymunk's bulk read ``raw`` (one record of ``stride`` floats per body) into ``state``.

    ``columns[k]`` is where field ``k`` of ``x, y, angle, vx, vy, omega`` lies in a record;
    the robots' rows (the first ``len(pose)``) are also copied into ``pose`` and ``velocity``.
    """
    stride = raw.size // state.shape[0]
    for j in range(state.shape[0]):
        for k in range(6):
            state[j, k] = raw[j * stride + columns[k]]
    for i in range(pose.shape[0]):
        for k in range(3):
            pose[i, k] = state[i, k]
            velocity[i, k] = state[i, 3 + k]


@njit(void(float64[:, :], float64[:, :], float64[:, :]), cache=True)
def body_velocities(pose: np.ndarray, velocity: np.ndarray, out: np.ndarray) -> None:
    """Every robot's world velocity ``(vx, vy)`` in its body frame, ``(forward, left)``: rotated by −theta.

    >>> out = np.empty((1, 2))
    >>> body_velocities(np.array([[0.0, 0.0, math.pi / 2]]), np.array([[0.0, 2.0, 0.0]]), out)
    >>> np.round(out, 12).tolist()
    [[2.0, 0.0]]
    """
    for i in range(pose.shape[0]):
        c, s = math.cos(pose[i, 2]), math.sin(pose[i, 2])
        vx, vy = velocity[i, 0], velocity[i, 1]
        out[i, 0] = c * vx + s * vy
        out[i, 1] = -s * vx + c * vy


@njit(float64(float64, float64, float64, float64, float64[:, :], F, F), cache=True)
def route_closest(
    x: float, y: float, since: float, window: float, points: np.ndarray, start: np.ndarray, length: np.ndarray
) -> float:
    """Arc length of the point of a polyline route nearest ``(x, y)``, at or ahead of ``since``.

    The route is ``points`` ``(m, 2)``; segment ``k`` runs from ``points[k]`` to ``points[k + 1]``,
    starts ``start[k]`` along the route and is ``length[k]`` long. Searched are the segments that
    reach ``since`` and start by ``window`` (a run of consecutive ones); in the first, only the
    part at or after ``since``. Of equally near points the earliest wins.

    >>> square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    >>> starts, lengths = np.array([0.0, 2.0]), np.array([2.0, 2.0])
    >>> route_closest(1.5, 0.5, 0.0, 3.0, square, starts, lengths)  # on the first leg
    1.5
    >>> route_closest(0.5, 0.5, 1.0, 3.0, square, starts, lengths)  # not behind where it got to
    1.0
    """
    first = max(np.searchsorted(start, since, side="right") - 1, 0)
    last = np.searchsorted(start, window, side="right")
    best, best_u, best_distance = first, 0.0, math.inf
    for k in range(first, last):
        dx, dy = points[k + 1, 0] - points[k, 0], points[k + 1, 1] - points[k, 1]
        rx, ry = x - points[k, 0], y - points[k, 1]
        u = min(max((rx * dx + ry * dy) / (length[k] * length[k]), 0.0), 1.0)
        if k == first:  # only the first segment can hold ``since`` inside it: none behind it counts
            u = max(u, min(max((since - start[first]) / length[first], 0.0), 1.0))
        distance = math.hypot(u * dx - rx, u * dy - ry)
        if distance < best_distance:
            best, best_u, best_distance = k, u, distance
    return start[best] + best_u * length[best]
