"""Robots in their own processes: the keys and frames between the world and its agents.

``swarm world`` runs the physics (world, IMUs, the leader's motion source) in
real time and is the Zenoh hub; each ``swarm agent`` runs one robot's brain
(:class:`agents.robot.RobotAgent`) in a process of its own, on this machine or
another, as a client of that hub (or of a Zenoh router both connect to). What
crosses between them, per robot, every world tick (``dt``, 10 ms by default)::

    world → agent   swarm/<swarm>/robot/<id>/sensor   SENSOR frame (below)
    agent → world   swarm/<swarm>/robot/<id>/drive    DRIVE frame, answering the latest SENSOR
    agent           swarm/<swarm>/presence/<id>       its liveliness token, while it runs
    world           swarm/<swarm>/world               the world's liveliness token

and between the agents themselves, straight over Zenoh, what they send
in-process too: the leader's symbols and keyframes, and election traffic.

**SENSOR** (sender :data:`comms.wire.RESERVED_SENDER`, seq the tick, stamp the tick time),
payload big-endian: ``u8 flags`` (bit 0: an IMU sample is included; bit 1: end
of run, nothing else is valid; bit 2: the robot is powered off, crashed: its
brain is down until a frame without it), ``f64 t`` (the tick time), ``f64 x, y,
θ`` (the robot's pose from odometry, which in the simulator is the truth),
``f64 vx, vy, ω`` (its velocity in its body frame, from wheel odometry), ``f64
t, ax, ay, gyro`` (the IMU sample, NaN when there is none; gyro NaN when the IMU
has none), ``f64 battery`` (its battery gauge, a fraction), ``u32 echo`` (the
epoch of the robot's latest DRIVE the world accepted; 0 before one), then
``u16 k`` and ``k`` range-and-bearing readings of this robot's sensor, each
``u16 target, f64 range, f64 bearing`` (bearing in its body frame; flag bit 3:
its sensor read this tick, so that reading nobody differs from not reading;
``k = 0`` otherwise). The world sends readings only with
``follower.correction = "range_bearing"``, at ``range_bearing.rate_hz``.

**DRIVE** (sender the robot, term the robot's term, stamp the SENSOR time it
answers, seq a millisecond clock of that time, :func:`drive_seq`, epoch the
agent's, drawn at start), payload ``u8 flags`` (bit 0: *leading*, drive me
from the scenario's motion source; bit 1: *calibrating*, hold me still),
``u8 handed`` (why this robot last handed the lead on: an index into
:data:`HANDOVER_REASONS`, 0 for none), ``f64 v, ω``.

**The run's id.** The world draws the run's id (``comms.wire.RunKey``) and
every frame of the run carries it, so frames captured in another run are
dropped. An agent learns it by a handshake no capture can answer: until its
run is known it answers each SENSOR frame with a DRIVE that holds the robot
still, in that frame's run, under its own fresh random epoch; the world takes
only DRIVE frames of its own run and echoes the epoch of the latest in every
SENSOR frame for that robot. The first SENSOR frame that echoes the agent's
epoch is of the live world's run: the agent adopts that run, and from then on
drops every frame of any other.

The world stops a robot whose agent has gone: when its presence token
disappears (a killed process's socket closes: milliseconds on loopback) or
when it has answered no SENSOR for ``drive_timeout`` seconds of simulated
time (a hung or cut-off agent). The world drives, as the leader, the robot
whose fresh DRIVE frames say *leading* (the highest term if several do).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from comms.wire import RESERVED_SENDER, Frame, Kind

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

_SENSOR = struct.Struct(">Bd3d3d4ddIH")
_READING = struct.Struct(">Hdd")
_DRIVE = struct.Struct(">BBdd")
IMU_SAMPLE, END_OF_RUN, POWERED_OFF, RANGE_BEARING = 0x01, 0x02, 0x04, 0x08
HANDOVER_REASONS = ("", "schedule", "battery", "command", "goal")
"""What a DRIVE frame's ``handed`` byte indexes: the trigger of the robot's last handover."""
LEADING, CALIBRATING = 0x01, 0x02


@dataclass(frozen=True)
class Sensor:
    """What a robot's agent learns from the world in one tick.

    Attributes:
        t: the tick time, seconds.
        pose: ``(x, y, θ)`` from odometry.
        velocity: ``(vx, vy, ω)`` in the body frame.
        imu: ``(t, ax, ay, gyro)`` if the IMU sampled this tick.
        end: the end-of-run marker (the other fields mean nothing).
        echo: the epoch of the robot's latest DRIVE frame the world accepted (0: none yet).
        battery: its battery gauge, a fraction.
        powered: false while the world has it crashed.
        readings: ``(target, range m, bearing rad)`` of each robot its range-and-bearing
            sensor read this tick, if it read this tick (``None``: it did not).
    """

    t: float
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu: tuple[float, float, float, float] | None = None
    end: bool = False
    echo: int = 0
    battery: float = 1.0
    powered: bool = True
    readings: tuple[tuple[int, float, float], ...] | None = None


def sensor_frame(robot_seq: int, sensor: Sensor, epoch: int = 0) -> Frame:
    """The SENSOR frame carrying ``sensor`` (``robot_seq``: the world's tick count; ``epoch``: the world's).

    >>> s = Sensor(0.5, (1.0, 2.0, 0.1), (0.3, 0.0, 0.0), (0.5, 0.01, -0.02, math.nan))
    >>> back = read_sensor(sensor_frame(50, s))
    >>> back.pose, back.imu[:3], back.readings
    ((1.0, 2.0, 0.1), (0.5, 0.01, -0.02), None)
    >>> read_sensor(sensor_frame(50, Sensor(0.5, readings=((3, 1.5, -0.25),)))).readings
    ((3, 1.5, -0.25),)
    """
    imu = sensor.imu if sensor.imu is not None else (math.nan,) * 4
    readings = sensor.readings or ()
    flags = (IMU_SAMPLE if sensor.imu is not None else 0) | (END_OF_RUN if sensor.end else 0)
    flags |= (0 if sensor.powered else POWERED_OFF) | (RANGE_BEARING if sensor.readings is not None else 0)
    payload = _SENSOR.pack(
        flags, sensor.t, *sensor.pose, *sensor.velocity, *imu, sensor.battery, sensor.echo, len(readings)
    ) + b"".join(_READING.pack(*reading) for reading in readings)
    return Frame(Kind.SENSOR, 0, RESERVED_SENDER, robot_seq, sensor.t, payload, epoch=epoch)


def read_sensor(frame: Frame) -> Sensor:
    """The :class:`Sensor` of a SENSOR frame.

    Raises:
        ValueError: not a SENSOR frame, a payload of the wrong size, or non-finite readings.
    """
    payload = frame.payload
    if frame.kind != Kind.SENSOR or len(payload) < _SENSOR.size:
        raise ValueError(f"not a sensor frame: {frame.kind.name}, {len(payload)} bytes")
    flags, t, *rest, battery, echo, k = _SENSOR.unpack_from(payload)
    if len(payload) != _SENSOR.size + k * _READING.size:
        raise ValueError(f"a sensor frame of {len(payload)} bytes announcing {k} readings")
    imu = tuple(rest[6:10]) if flags & IMU_SAMPLE else None
    if not math.isfinite(battery):
        raise ValueError("a sensor frame with a non-finite battery")
    readings = tuple(_READING.iter_unpack(payload[_SENSOR.size :]))
    if not all(math.isfinite(d) and math.isfinite(b) for _, d, b in readings):
        raise ValueError("a sensor frame with a non-finite range or bearing")
    powered = not flags & POWERED_OFF
    return Sensor(
        t,
        tuple(rest[0:3]),
        tuple(rest[3:6]),
        imu,
        bool(flags & END_OF_RUN),
        echo,
        battery,
        powered,
        readings if flags & RANGE_BEARING else None,
    )


@dataclass(frozen=True)
class Drive:
    """What a robot's agent asks of its wheels, answering the sensor frame of time ``t``.

    Attributes:
        t: the time of the sensor frame it answers.
        v: forward speed, m/s.
        omega: turn rate, rad/s.
        leading: the robot leads: the world drives it from the motion source.
        calibrating: its IMU is calibrating: hold it still.
        term: the robot's leadership term.
        handed: why it last handed the lead on (one of :data:`HANDOVER_REASONS`; "" for never).
    """

    t: float
    v: float = 0.0
    omega: float = 0.0
    leading: bool = False
    calibrating: bool = False
    term: int = 0
    handed: str = ""


def drive_seq(last: int, t: float) -> int:
    """The next DRIVE sequence number: a millisecond clock of ``t``, and always above ``last``.

    A clock rather than a count, so that an agent restarted for the same robot
    sends frames the world's replay guard takes as newer.

    >>> drive_seq(0, 1.25), drive_seq(1250, 1.2501)
    (1250, 1251)
    """
    return max(last + 1, math.floor(1000.0 * t))


def drive_frame(robot: int, seq: int, drive: Drive, epoch: int = 0) -> Frame:
    """The DRIVE frame of robot ``robot`` (``seq`` from :func:`drive_seq`; ``epoch``: its agent's).

    >>> read_drive(drive_frame(3, 1250, Drive(1.25, 0.4, -0.1, term=2)))
    Drive(t=1.25, v=0.4, omega=-0.1, leading=False, calibrating=False, term=2, handed='')
    """
    flags = (LEADING if drive.leading else 0) | (CALIBRATING if drive.calibrating else 0)
    handed = HANDOVER_REASONS.index(drive.handed) if drive.handed in HANDOVER_REASONS else 0
    payload = _DRIVE.pack(flags, handed, drive.v, drive.omega)
    return Frame(Kind.DRIVE, drive.term, robot, seq, drive.t, payload, epoch=epoch)


def read_drive(frame: Frame) -> Drive:
    """The :class:`Drive` of a DRIVE frame.

    Raises:
        ValueError: not a DRIVE frame, a payload of the wrong size, or a non-finite twist.
    """
    if frame.kind != Kind.DRIVE or len(frame.payload) != _DRIVE.size:
        raise ValueError(f"not a drive frame: {frame.kind.name}, {len(frame.payload)} bytes")
    flags, handed, v, omega = _DRIVE.unpack(frame.payload)
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ValueError("a drive frame with a non-finite twist")
    if handed >= len(HANDOVER_REASONS):
        raise ValueError(f"a drive frame with an unknown handover reason {handed}")
    leading, calibrating = bool(flags & LEADING), bool(flags & CALIBRATING)
    return Drive(frame.stamp, v, omega, leading, calibrating, frame.term, HANDOVER_REASONS[handed])
