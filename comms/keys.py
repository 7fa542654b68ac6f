"""The key expressions the project uses, built in one place so every robot agrees.

===============================================  =================================================
``swarm/<swarm>/robot/<id>/symbols``             a leader's eight-star symbols and keyframes
``swarm/<swarm>/robot/<id>/election``            robot ``<id>``'s heartbeats (as leader), pre-vote
                                                 and vote requests (as candidate)
``swarm/<swarm>/robot/<id>/election/<target>``   its answers and transfers meant for ``<target>``
``swarm/<swarm>/robot/<id>/command``             commands addressed to robot ``<id>``
``swarm/<swarm>/robot/<id>/formation``           a leader's plan of the formation's slots (``front``)
``swarm/<swarm>/presence/<id>``                  robot ``<id>``'s presence (liveliness) token
``swarm/<swarm>/robot/<id>/sensor``              multi-process runs: the world's sensor frames for ``<id>``
``swarm/<swarm>/robot/<id>/drive``               multi-process runs: ``<id>``'s agent's drive commands
``swarm/<swarm>/world``                          multi-process runs: the world's presence token
===============================================  =================================================

Every key names a robot: the sender's, except on ``command`` and ``sensor``
keys, which name the robot they are for (their sender is no robot:
``comms.wire.RESERVED_SENDER``). So a receiver (and the fault layer's
partitions) knows who sent a message before decoding it, and drops a frame
whose header claims anyone else (:func:`sender`; ``comms.wire.Inbox``).

Pass ``"*"`` for the robot to get the pattern over every robot of the swarm.
"""

from __future__ import annotations

import functools

from comms.bus import check_key
from comms.wire import RESERVED_SENDER

Robot = int | str


def _robot(robot: Robot) -> str:
    if isinstance(robot, bool) or not (robot == "*" or (isinstance(robot, int) and robot >= 0)):
        raise ValueError(f"a robot is an id >= 0 or '*', got {robot!r}")
    return str(robot)


def _key(swarm: str, *chunks: str) -> str:
    if "/" in swarm:
        raise ValueError(f"a swarm name is one chunk, got {swarm!r}")
    return check_key("/".join(("swarm", swarm, *chunks)), pattern=True)


def symbols(swarm: str, robot: Robot) -> str:
    """Where a leader publishes its symbols.

    >>> symbols("demo", 3)
    'swarm/demo/robot/3/symbols'
    >>> symbols("demo", "*")
    'swarm/demo/robot/*/symbols'
    """
    return _key(swarm, "robot", _robot(robot), "symbols")


def formation(swarm: str, robot: Robot) -> str:
    """Where a leader publishes its plan of the formation's slots.

    >>> formation("demo", 3)
    'swarm/demo/robot/3/formation'
    """
    return _key(swarm, "robot", _robot(robot), "formation")


def command(swarm: str, robot: Robot) -> str:
    """Where commands for one robot go.

    >>> command("demo", 2)
    'swarm/demo/robot/2/command'
    """
    return _key(swarm, "robot", _robot(robot), "command")


def election(swarm: str, robot: Robot, target: int | None = None) -> str:
    """Where ``robot`` broadcasts its election traffic, or sends what is meant for ``target`` alone.

    >>> election("demo", 3)
    'swarm/demo/robot/3/election'
    >>> election("demo", 3, 1)
    'swarm/demo/robot/3/election/1'
    """
    chunks = ("robot", _robot(robot), "election") + (() if target is None else (_robot(target),))
    return _key(swarm, *chunks)


def election_pattern(swarm: str) -> str:
    """Everything of the swarm's election: the one pattern every elector subscribes to.

    >>> election_pattern("demo")
    'swarm/demo/robot/*/election/**'
    """
    return _key(swarm, "robot", "*", "election", "**")


def presence(swarm: str, robot: Robot) -> str:
    """The key a robot announces (``bus.announce``) and others watch.

    >>> presence("demo", 5)
    'swarm/demo/presence/5'
    """
    return _key(swarm, "presence", _robot(robot))


def presence_robot(key: str) -> int | None:
    """The robot whose presence token ``key`` is (the inverse of :func:`presence`), or ``None``.

    ``None`` too for an id no robot can have (at or above the wire's reserved
    sender, 0xFFFF): a token is anyone's to declare.

    >>> presence_robot("swarm/demo/presence/4"), presence_robot("swarm/demo/presence/x")
    (4, None)
    >>> presence_robot("swarm/demo/presence/65535"), presence_robot("swarm/demo/presence/99999999999")
    (None, None)
    """
    head, _, tail = key.rpartition("/")
    if not (head.endswith("/presence") and tail.isascii() and tail.isdigit()):
        return None
    robot = int(tail)
    return robot if robot < RESERVED_SENDER else None


@functools.lru_cache(maxsize=4096)  # a swarm uses a few keys over and over, for every frame
def robot_of(key: str) -> int | None:
    """The robot a key names (``swarm/<swarm>/robot/<id>/...``), or ``None`` if it names none.

    >>> robot_of("swarm/demo/robot/3/symbols"), robot_of("swarm/demo/robot/x/symbols")
    (3, None)
    >>> robot_of("swarm/demo/presence/3"), robot_of("swarm/demo/robot/65535/drive")
    (None, None)
    """
    chunks = key.split("/")
    if len(chunks) < 5 or chunks[0] != "swarm" or chunks[2] != "robot":
        return None
    tail = chunks[3]
    if not (tail.isascii() and tail.isdigit()):
        return None
    robot = int(tail)
    return robot if robot < RESERVED_SENDER else None


_FOR_ROBOT = frozenset({"command", "sensor"})  # keys that name their recipient; their sender is no robot


@functools.lru_cache(maxsize=4096)
def sender(key: str) -> int | None:
    """Who a frame on ``key`` must say sent it: the robot the key names, or the reserved sender.

    ``command`` and ``sensor`` keys name the robot they are *for*; what comes
    on them is sent by ``comms.wire.RESERVED_SENDER`` (the operator, the world).
    ``None`` for a key that names no robot: nothing on it is anyone's.

    >>> sender("swarm/demo/robot/2/election/5"), sender("swarm/demo/robot/2/command")
    (2, 65535)
    >>> sender("swarm/demo/world") is None
    True
    """
    robot = robot_of(key)
    if robot is None:
        return None
    return RESERVED_SENDER if key.split("/")[4] in _FOR_ROBOT else robot


def sensor(swarm: str, robot: Robot) -> str:
    """Where the world publishes robot ``robot``'s sensor frames (multi-process runs).

    >>> sensor("demo", 2)
    'swarm/demo/robot/2/sensor'
    """
    return _key(swarm, "robot", _robot(robot), "sensor")


def drive(swarm: str, robot: Robot) -> str:
    """Where robot ``robot``'s agent publishes its drive commands (``"*"``: every robot's).

    >>> drive("demo", "*")
    'swarm/demo/robot/*/drive'
    """
    return _key(swarm, "robot", _robot(robot), "drive")


def world(swarm: str) -> str:
    """The world's presence token in a multi-process run: agents exit when it goes.

    >>> world("demo")
    'swarm/demo/world'
    """
    return _key(swarm, "world")
