"""The comms bench's two processes: a leader that sends, a follower that receives and times.

Two sessions with the project's settings
(:func:`comms.zenoh_config.session_config`: loopback, multicast scouting off,
explicit ``tcp/127.0.0.1`` endpoints, shared memory off, open without
waiting). The calling process is the *follower*: a peer that listens, as the
hub of :class:`comms.zenoh_bus.ZenohNetwork` does. The *leader* is a fresh
interpreter (``python -m swarm.bench.link``), by default a client that
connects to it, as a bus of the network is. Every publisher uses congestion
control *block*, as :class:`comms.zenoh_bus.ZenohBus` does, so nothing is
dropped and a slow side slows the other instead. The two streams
(:mod:`swarm.bench.streams`) reach the follower's one subscriber, in order.

The run has three phases. In the *latency* phase the streams alternate,
paced, so each sees the same idle link; then each stream in turn is sent as
fast as the leader can (the *throughput* phases). Nothing sleeps and hopes:
the leader says hello until the follower answers (the follower declared its
subscriber first, so by then the leader routes to it), and after each phase
waits for the follower's acknowledgement, which travels behind everything
the follower received. A watchdog thread wakes the follower's blocking
``recv()`` (with a message to itself) if the leader dies or time runs out.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import zenoh

from agents.eightstar import StarCodec
from comms.keys import symbols as symbols_key
from comms.zenoh_config import free_port, session_config
from swarm.bench.streams import SymbolSink, SymbolSource, raw_payload, raw_stamp

_BLOCK = zenoh.CongestionControl.BLOCK
_HELLO, _END, _ABORT = b"hello", b"end", b"abort"
_LATENCY, _RAW, _SYMBOLS = 1, 2, 3  # the phases, in order; 0 answers a hello


@dataclass(frozen=True)
class CommsPlan:
    """What one ``swarm bench comms`` run sends.

    Args:
        latency: measured messages per stream in the latency phase.
        warmup: messages per stream sent first and not measured (connections,
            caches and allocators settle).
        messages: symbols frames in the throughput phase.
        raw_messages: raw messages in the throughput phase (ten times more by
            default: raw Zenoh is that much faster, and a window of a tenth of
            a second would measure little).
        interval_us: microseconds between two sends in the latency phase (the
            streams alternate, so each stream sends every two intervals).
        samples: eight-star samples per frame (1 in the simulator).
        key: the swarm's key: with one, every frame carries an HMAC tag.
        connect_mode: what the leader's session is, ``client`` (as a bus of
            :class:`comms.zenoh_bus.ZenohNetwork` is by default) or ``peer``.
        poll: the follower spins on ``try_recv()`` instead of blocking in
            ``recv()`` (saves a thread wake-up per message; costs a core).
        timeout: seconds the whole run may take before it is called failed.
    """

    latency: int = 3000
    warmup: int = 200
    messages: int = 30000
    raw_messages: int = 300000
    interval_us: float = 500.0
    samples: int = 1
    key: str = ""
    connect_mode: str = "client"
    poll: bool = False
    timeout: float = 120.0

    def __post_init__(self) -> None:
        if self.latency < 1 or self.warmup < 0 or min(self.messages, self.raw_messages) < 2:
            raise ValueError("latency must be >= 1, warmup >= 0 and messages and raw messages >= 2")
        if self.samples < 1:
            raise ValueError(f"samples per frame must be at least 1, got {self.samples}")
        if not self.interval_us >= 0 or not self.timeout > 0:
            raise ValueError("interval must be >= 0 and timeout positive")
        if self.connect_mode not in ("client", "peer"):
            raise ValueError(f"connect mode must be 'client' or 'peer', got {self.connect_mode!r}")


@dataclass(frozen=True)
class _Keys:
    """The run's key expressions: under a swarm name of its own, so no two runs ever meet."""

    swarm: str

    @property
    def data(self) -> str:
        return f"swarm/{self.swarm}/**"

    @property
    def symbols(self) -> str:
        return symbols_key(self.swarm, 0)

    @property
    def raw(self) -> str:
        return f"swarm/{self.swarm}/bench/raw"

    @property
    def control(self) -> str:
        return f"swarm/{self.swarm}/bench/control"

    @property
    def ack(self) -> str:
        return f"bench/{self.swarm}/ack"


# ---------------------------------------------------------------- the leader process


def _leader_main(argv: list[str]) -> int:
    """The leader process: ``python -m swarm.bench.comms_bench ENDPOINT SWARM PLAN_JSON``.

    Prints its report (the frame size, its send rates) as one JSON line; a
    failure is a traceback on stderr and exit status 1, which the follower raises.
    """
    endpoint, swarm, plan = argv
    print(json.dumps(_lead(CommsPlan(**json.loads(plan)), endpoint, _Keys(swarm))), flush=True)
    return 0


def _lead(plan: CommsPlan, endpoint: str, keys: _Keys) -> dict:
    """Connect, say hello, send the three phases; the frame size and the send rates."""
    session = zenoh.open(session_config(plan.connect_mode, [], [endpoint]))
    try:
        leader = _Leader(plan, session, keys)
        report = leader.run()
        leader.close()
        return report
    finally:
        session.close()


class _Leader:
    """The leader's side of the run, on its session."""

    def __init__(self, plan: CommsPlan, session: zenoh.Session, keys: _Keys) -> None:
        self.plan = plan
        self._parent = os.getppid()
        self._deadline = time.monotonic() + plan.timeout
        self._acks = session.declare_subscriber(keys.ack, zenoh.handlers.FifoChannel(1024))
        self._raw = session.declare_publisher(keys.raw, congestion_control=_BLOCK)
        self._symbols = session.declare_publisher(keys.symbols, congestion_control=_BLOCK)
        self._control = session.declare_publisher(keys.control, congestion_control=_BLOCK)
        self._source = SymbolSource(StarCodec(bits=8), plan.samples, plan.key.encode() or None)
        self.size = len(SymbolSource(StarCodec(bits=8), plan.samples, plan.key.encode() or None).frame(0.0))

    def send_raw(self) -> None:
        self._raw.put(raw_payload(time.monotonic_ns(), self.size))

    def send_symbols(self) -> None:
        self._symbols.put(self._source.frame(time.monotonic_ns() * 1e-9))

    def run(self) -> dict:
        plan = self.plan
        self._await(0, hello=True)
        step, due = int(plan.interval_us * 1e3), time.monotonic_ns()
        for _ in range(plan.warmup + plan.latency):
            for send in (self.send_raw, self.send_symbols):
                wait = due - time.monotonic_ns()
                if wait > 0:
                    time.sleep(wait * 1e-9)
                send()
                due += step
        self._control.put(_END)
        self._await(_LATENCY)
        rates = {}
        bursts = (
            (_RAW, "raw", self.send_raw, plan.raw_messages),
            (_SYMBOLS, "symbols", self.send_symbols, plan.messages),
        )
        for phase, name, send, count in bursts:
            start = time.perf_counter()
            for _ in range(count):
                send()
            rates[name] = count / (time.perf_counter() - start)
            self._control.put(_END)
            self._await(phase)
        return {"size": self.size, "send_rate": rates}

    def _await(self, phase: int, hello: bool = False) -> None:
        """Until the follower acknowledges ``phase``; with ``hello``, say hello until it answers.

        Before the follower's answer the leader may not route to it yet (its
        subscriber's declaration may still be on its way), so hello is sent
        again every 10 ms; the answer travels behind the declaration.
        """
        resend = time.monotonic()
        while True:
            while (sample := self._acks.try_recv()) is not None:
                if sample.payload.to_bytes()[0] == phase:
                    return
            now = time.monotonic()
            if now > self._deadline or os.getppid() != self._parent:
                raise TimeoutError(f"the follower did not acknowledge phase {phase}")
            if hello and now >= resend:
                self._control.put(_HELLO)
                resend = now + 0.01
            time.sleep(2e-4)

    def close(self) -> None:
        for entity in (self._acks, self._raw, self._symbols, self._control):
            entity.undeclare()


# ---------------------------------------------------------------- the follower (this process)


@dataclass
class Stream:
    """What the follower recorded of one stream in one phase (times from ``time.monotonic_ns()``)."""

    latencies: list[int]
    count: int = 0
    first_sent: int = 0
    last_received: int = 0


@dataclass(frozen=True)
class Link:
    """A finished run: per ``latency_raw``, ``latency_symbols``, ``burst_raw``, ``burst_symbols``.

    Attributes:
        streams: what the follower recorded, per phase and stream.
        sender: the leader's report: the frame ``size`` and its ``send_rate`` per stream.
        elapsed: seconds from starting the leader to its exit.
    """

    streams: dict[str, Stream]
    sender: dict
    elapsed: float


def run_link(plan: CommsPlan) -> Link:
    """Run the leader process against this one; what the follower recorded and the leader reported.

    Raises:
        RuntimeError: the leader process failed or the run took longer than ``plan.timeout``.
    """
    keys = _Keys(f"bench{secrets.token_hex(4)}")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(session_config("peer", [endpoint], []))
    leader: subprocess.Popen[str] | None = None
    try:
        sub = session.declare_subscriber(keys.data, zenoh.handlers.FifoChannel(1 << 14))
        ack = session.declare_publisher(keys.ack, congestion_control=_BLOCK)
        started = time.monotonic()
        # A fresh interpreter rather than multiprocessing: nothing depends on how
        # the caller's main module is written (spawn re-imports it). It finds
        # this very source tree first, installed or not.
        root = str(Path(__file__).resolve().parents[2])
        path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
        leader = subprocess.Popen(
            [sys.executable, "-m", __name__, endpoint, keys.swarm, json.dumps(asdict(plan))],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=os.environ | {"PYTHONPATH": path},
        )
        done = threading.Event()
        watchdog = threading.Thread(
            target=_watch, args=(session, keys, leader, done, started + plan.timeout), daemon=True
        )
        watchdog.start()
        try:
            streams = _follow(plan, keys, sub, ack)
        except _AbortedError:
            leader.kill()
            _, err = leader.communicate()
            raise RuntimeError(
                f"bench comms: the leader process failed or the run timed out\n{err}"
            ) from None
        finally:
            done.set()
            watchdog.join()
        out, err = leader.communicate(timeout=plan.timeout)
        elapsed = time.monotonic() - started
        if leader.returncode != 0:
            raise RuntimeError(f"bench comms: the leader process failed\n{err}")
        sub.undeclare()
        ack.undeclare()
    finally:
        if leader is not None and leader.poll() is None:
            leader.kill()
            leader.wait()
        session.close()
    return Link(streams, json.loads(out), elapsed)


class _AbortedError(Exception):
    """The watchdog woke the follower: the leader died or time ran out."""


def _watch(
    session: zenoh.Session, keys: _Keys, leader: subprocess.Popen[str], done: threading.Event, deadline: float
) -> None:
    """Wake the follower's blocking ``recv()`` (with a message to itself) if the run cannot finish."""
    while not done.wait(0.05):
        if leader.poll() is not None or time.monotonic() > deadline:
            session.put(keys.control, _ABORT)
            return


def _follow(plan: CommsPlan, keys: _Keys, sub: zenoh.Subscriber, ack: zenoh.Publisher) -> dict[str, Stream]:
    """Receive until the leader's last phase is acknowledged."""
    sink = SymbolSink(StarCodec(bits=8), plan.key.encode() or None)
    latency = {"raw": Stream([]), "symbols": Stream([])}
    burst = {"raw": Stream([]), "symbols": Stream([])}
    phase = _LATENCY
    raw_key, symbols_key_, control_key = keys.raw, keys.symbols, keys.control
    recv = _spin(sub) if plan.poll else sub.recv
    while True:
        sample = recv()
        key = str(sample.key_expr)
        if key == symbols_key_:
            sent = sink.take(sample.payload.to_bytes())
            now = time.monotonic_ns()
            name = "symbols"
            if sent is None:
                continue  # dropped by the inbox: counted in sink.inbox.dropped
        elif key == raw_key:
            sent = raw_stamp(sample.payload.to_bytes())
            now = time.monotonic_ns()
            name = "raw"
        elif key == control_key:
            what = sample.payload.to_bytes()
            if what == _ABORT:
                raise _AbortedError
            ack.put(bytes([0 if what == _HELLO else phase]))
            if what == _END:
                if phase == _SYMBOLS:
                    break
                phase += 1
            continue
        else:
            continue
        stream = (latency if phase == _LATENCY else burst)[name]
        if phase != _LATENCY or stream.count >= plan.warmup:
            stream.latencies.append(now - sent)
        if stream.count == 0:
            stream.first_sent = sent
        stream.count += 1
        stream.last_received = now
    dropped = sum(sink.inbox.dropped.values())
    if dropped:
        raise RuntimeError(
            f"bench comms: the follower's inbox dropped {dropped} frames: {sink.inbox.dropped}"
        )
    return {"latency_" + k: v for k, v in latency.items()} | {"burst_" + k: v for k, v in burst.items()}


def _spin(sub: zenoh.Subscriber) -> Callable[[], zenoh.Sample]:
    """A ``recv()`` that spins on ``try_recv()``: no thread wake-up, one core busy."""

    def recv() -> zenoh.Sample:
        while (sample := sub.try_recv()) is None:
            pass
        return sample

    return recv


if __name__ == "__main__":
    sys.exit(_leader_main(sys.argv[1:]))
