"""The key expressions the project uses, built in one place so every robot agrees.

======================================  ==========================================
``swarm/<swarm>/robot/<id>/symbols``    a leader's eight-star symbols, one per tick
``swarm/<swarm>/robot/<id>/heartbeat``  a robot's heartbeat
``swarm/<swarm>/robot/<id>/command``    commands addressed to robot ``<id>``
``swarm/<swarm>/election/...``          election traffic (chunks the election picks)
``swarm/<swarm>/presence/<id>``         robot ``<id>``'s presence token
======================================  ==========================================

Pass ``"*"`` for the robot to get the pattern over every robot of the swarm.
"""

from __future__ import annotations

from comms.bus import check_key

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


def heartbeat(swarm: str, robot: Robot) -> str:
    """Where a robot publishes its heartbeat.

    >>> heartbeat("demo", 0)
    'swarm/demo/robot/0/heartbeat'
    """
    return _key(swarm, "robot", _robot(robot), "heartbeat")


def command(swarm: str, robot: Robot) -> str:
    """Where commands for one robot go.

    >>> command("demo", 2)
    'swarm/demo/robot/2/command'
    """
    return _key(swarm, "robot", _robot(robot), "command")


def election(swarm: str, *chunks: str | int) -> str:
    """An election key; the election code picks the chunks (``"**"`` for all of them).

    >>> election("demo", "vote", 4)
    'swarm/demo/election/vote/4'
    >>> election("demo", "**")
    'swarm/demo/election/**'
    """
    if not chunks:
        raise ValueError("an election key needs at least one chunk after 'election'")
    return _key(swarm, "election", *(str(chunk) for chunk in chunks))


def presence(swarm: str, robot: Robot) -> str:
    """The key a robot announces (``bus.announce``) and others watch.

    >>> presence("demo", 5)
    'swarm/demo/presence/5'
    """
    return _key(swarm, "presence", _robot(robot))
