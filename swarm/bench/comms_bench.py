"""``swarm bench comms``: eight-star symbols between two processes over Zenoh, against raw Zenoh.

A leader process encodes eight-star symbols into wire frames as
:class:`agents.leader.LeaderBrain` does and publishes them; this process, the
follower, decodes them as :class:`agents.follower.FollowerBrain` does. Beside
them, on the same link and sessions, raw Zenoh puts of payloads of the same
size (how, and how the two processes keep in step: :mod:`swarm.bench.link`).

Latency is one way, from just before the leader encodes (or puts) to just
after the follower has decoded (or holds the bytes), both read from
``time.monotonic_ns()``, which on Linux is one clock for every process:
median, p99 and max over the paced latency phase. Throughput is messages per
second counted at the follower, from the first send to the last receipt of a
burst; the latency under that load (queueing) goes to the JSON only. The
codec's own cost, in one process and without transport, is timed too, to say
where the symbols' extra latency comes from.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from swarm.bench.link import CommsPlan, Link, run_link
from swarm.bench.report import latency_stats, table, write_json
from swarm.bench.streams import codec_alone


def bench_comms(plan: CommsPlan) -> dict:
    """Run the two processes and return every number measured (what ``--json`` writes).

    Raises:
        RuntimeError: the leader process failed, the run took longer than
            ``plan.timeout``, or messages went missing.
    """
    return _results(plan, run_link(plan))


def _results(plan: CommsPlan, link: Link) -> dict:
    streams, sender = link.streams, link.sender
    out: dict = {
        "plan": asdict(plan) | {"key": bool(plan.key)},
        "zenoh": _zenoh_version(),
        "topology": f"leader {plan.connect_mode} → listening follower peer, tcp/127.0.0.1",
        "size_bytes": sender["size"],
        "elapsed_s": link.elapsed,
        "codec_alone": codec_alone(samples=plan.samples, key=plan.key.encode() or None),
    }
    for name, sent in (("raw", plan.raw_messages), ("symbols", plan.messages)):
        burst = streams[f"burst_{name}"]
        if burst.count != sent or streams[f"latency_{name}"].count != plan.warmup + plan.latency:
            raise RuntimeError(f"bench comms: {name}: messages went missing")
        out[name] = {
            "latency": latency_stats(streams[f"latency_{name}"].latencies),
            "throughput_msgs_per_s": burst.count / ((burst.last_received - burst.first_sent) * 1e-9),
            "leader_send_msgs_per_s": sender["send_rate"][name],
            "latency_under_load": latency_stats(burst.latencies),
        }
    return out


def _zenoh_version() -> str:
    try:
        return version("eclipse-zenoh")
    except PackageNotFoundError:
        return "unknown"


def format_comms(result: dict) -> str:
    """The table ``swarm bench comms`` prints."""
    rows = []
    for name, label in (("raw", "raw zenoh put → receive"), ("symbols", "eight-star symbols")):
        r = result[name]
        lat = r["latency"]
        rows.append(
            [
                label,
                f"{lat['median_us']:,.0f}",
                f"{lat['p99_us']:,.0f}",
                f"{lat['max_us']:,.0f}",
                f"{r['throughput_msgs_per_s']:,.0f}",
            ]
        )
    plan = result["plan"]
    codec = result["codec_alone"]
    raw, sym = result["raw"], result["symbols"]
    lines = [
        f"swarm bench comms: 2 processes, zenoh {result['zenoh']}, {result['topology']}, "
        f"{result['size_bytes']}-byte messages ({plan['samples']} sample(s) per frame"
        f"{', HMAC-tagged' if plan['key'] else ''}), follower receives by "
        f"{'polling try_recv()' if plan['poll'] else 'blocking recv()'}",
        f"latency: {plan['latency']} messages per stream after {plan['warmup']} warm-up, "
        f"one send every {plan['interval_us']:g} µs alternating; throughput: {plan['raw_messages']} raw, "
        f"{plan['messages']} symbols",
        "",
        table(["stream", "median [µs]", "p99 [µs]", "max [µs]", "msgs/s"], rows),
        "",
        f"symbols over raw: median +{sym['latency']['median_us'] - raw['latency']['median_us']:,.0f} µs, "
        f"throughput {sym['throughput_msgs_per_s'] / raw['throughput_msgs_per_s']:.2f}× of raw; "
        f"codec alone in one process: encode {codec['encode_us']:.1f} µs, decode {codec['decode_us']:.1f} µs "
        "per frame",
        f"leader send rates (msgs/s): raw {raw['leader_send_msgs_per_s']:,.0f}, "
        f"symbols {sym['leader_send_msgs_per_s']:,.0f}; run took {result['elapsed_s']:.1f} s",
    ]
    if codec["encode_us"] + codec["decode_us"] > plan["interval_us"]:
        # Two cores: a busy leader or follower starves the Zenoh threads of both streams.
        lines.append(
            "note: the codec takes longer than an interval per frame, so the latency phase was "
            "not idle and its numbers include queueing (raise --interval)"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarm bench comms``."""
    d = CommsPlan()
    parser.add_argument(
        "--latency",
        type=int,
        default=d.latency,
        help=f"messages per stream timed for latency (default {d.latency})",
    )
    parser.add_argument(
        "--warmup",
        type=int,
        default=d.warmup,
        help=f"messages per stream sent first, not timed (default {d.warmup})",
    )
    parser.add_argument(
        "--messages",
        type=int,
        default=d.messages,
        help=f"symbols frames in the throughput phase (default {d.messages})",
    )
    parser.add_argument(
        "--raw-messages",
        type=int,
        default=d.raw_messages,
        help=f"raw messages in the throughput phase (default {d.raw_messages})",
    )
    parser.add_argument(
        "--interval",
        type=float,
        default=d.interval_us,
        metavar="US",
        help=f"µs between two latency-phase sends (default {d.interval_us:g})",
    )
    parser.add_argument(
        "--samples", type=int, default=d.samples, help="eight-star samples per frame (default 1)"
    )
    parser.add_argument("--key", default="", help="the swarm's key: HMAC-tag every frame (default: untagged)")
    parser.add_argument(
        "--connect-mode",
        choices=("client", "peer"),
        default=d.connect_mode,
        help="the leader's session mode (default client)",
    )
    parser.add_argument(
        "--poll", action="store_true", help="the follower spins on try_recv() instead of blocking"
    )
    parser.add_argument("--json", type=Path, help="also write the results to this JSON file")


def cmd_comms(args: argparse.Namespace) -> int:
    """Run ``swarm bench comms`` as ``args`` say, print the table, write the JSON if asked."""
    plan = CommsPlan(
        latency=args.latency,
        warmup=args.warmup,
        messages=args.messages,
        raw_messages=args.raw_messages,
        interval_us=args.interval,
        samples=args.samples,
        key=args.key,
        connect_mode=args.connect_mode,
        poll=args.poll,
    )
    result = bench_comms(plan)
    print(format_comms(result))
    if args.json is not None:
        print(f"wrote {write_json(args.json, result)}")
    return 0
