"""Cyclone DDS peers for large point clouds (tests/integration/ros_delivery.rs, benches/ros.rs).

    cloud_peer.py sub --topic /otm_sim/material_points [--best-effort] [--rcvbuf 64kB|4MB|default]
                      [--keep-all --max-samples 2] [--never-take | --take-delay S]
                      [--count N [--count-width W]] [--duration S] [--timeout S]
                      [--check grid|index|none [--grid-total N]]
    cloud_peer.py diag --name "otm_sim: publisher" --level 1 --contains "not acknowledged"
    cloud_peer.py diag --duration 10       (every /diagnostics message for 10 s from the first tick)
    cloud_peer.py clock --duration 3

`sub` prints "ready" on stderr once matched to a writer and "first" when the first cloud is in,
then one JSON document on stdout: every received cloud (receive wall time, stamp, width, bytes,
check result), the socket receive buffer Cyclone asked for, and the UDP counters of this network
namespace (/proc/net/snmp) before and after. `--rcvbuf` sets Cyclone's
`Internal/SocketReceiveBufferSize` min and max through CYCLONEDDS_URI, as the ROS 2 DDS tuning guide does
("default": leave Cyclone's default). Run only inside a loopback-only network namespace.
"""

import argparse
import json
import os
import sys
import time


def set_rcvbuf(size):
    if size and size != "default":
        os.environ["CYCLONEDDS_URI"] = (
            "<CycloneDDS><Domain><Internal>"
            f'<SocketReceiveBufferSize min="{size}" max="{size}"/>'
            "</Internal></Domain></CycloneDDS>"
        )


def udp_counters():
    """Udp: line of /proc/net/snmp (per network namespace) as a dict."""
    try:
        lines = [l.split() for l in open("/proc/net/snmp") if l.startswith("Udp:")]
        return {k: int(v) for k, v in zip(lines[0][1:], lines[1][1:])}
    except (OSError, IndexError, ValueError):
        return {}


def fast_octet_sequences():
    """Makes sequence<uint8> decode as one bytes object (same wire layout: uint32 length, then
    the bytes). `data: bytes` would do it, but this binding cannot build an XTypes type object
    for `bytes`."""
    from cyclonedds.idl import _machinery as m

    orig = m.PlainCdrV2SequenceOfPrimitiveMachine.deserialize

    def deserialize(self, buffer, *args, **kwargs):
        if self.size == 1 and self.code == "B":
            buffer.align(4)
            n = buffer.read("I", 4)
            return buffer.read_bytes(n)
        return orig(self, buffer, *args, **kwargs)

    m.PlainCdrV2SequenceOfPrimitiveMachine.deserialize = deserialize


def types():
    fast_octet_sequences()
    # sequence<octet> decodes into one bytes object rather than a Python list of ints (which
    # takes seconds for 24 MB): see fast_octet_sequences().
    from ros_idl import Clock, DiagnosticArray, PointCloud2

    return PointCloud2, DiagnosticArray, Clock


def fail(message, **extra):
    print(json.dumps({"error": message, **extra}))
    sys.exit(1)


def check_cloud(msg, kind, grid_total=0):
    """Compares the values with the pattern the sender used; returns the number of mismatches.

    grid  (tests/integration/ros_delivery.rs, the node's test double): point i has
          x = i % 1000, y = i // 1000, z = 0.5, density = 1 + i % 7, volume 0.25,
          mass = density / 4 (all exact in FLOAT32). With grid_total (the MPs in the
          simulation) a cloud narrower than that must hold exactly the rows of MPs 0, k, 2k, ...
          with k = ceil(grid_total / width) (publish.max_points: every k-th MP, its own values).
    index (benches/ros.rs): x = i % 65536, the other five fields 1, 2, 3, 4, 5 (4096 points
          checked).
    """
    import numpy as np

    n = msg.width * msg.height
    if len(msg.data) != n * msg.point_step or msg.point_step != 24:
        return n
    a = np.frombuffer(msg.data, dtype="<f4").reshape(n, 6)
    i = np.arange(n)
    if kind == "index" and n > 4096:
        # The bench checks 4096 evenly spread points (all of them would cost the Python
        # subscriber ~1 ms per 1e3 points and make it, not the transport, the bottleneck);
        # DDS delivers a sample whole or not at all.
        i = np.unique(np.linspace(0, n - 1, 4096).astype(np.int64))
        a = a[i]
        n = len(i)
    if kind == "grid" and grid_total and 0 < n < grid_total:
        k = -(-grid_total // n)
        if -(-grid_total // k) != n:
            return n  # not the width every k-th MP gives
        i = i * k
    if kind == "grid":
        dens = 1.0 + (i % 7)
        want = np.stack([i % 1000, i // 1000, np.full(n, 0.5), dens, np.full(n, 0.25), dens * 0.25], axis=1)
    else:
        want = np.stack([i % 65536] + [np.full(n, k) for k in (1, 2, 3, 4, 5)], axis=1)
    return int(np.count_nonzero(np.any(a != want.astype("<f4"), axis=1)))


def dds_name(ros_name):
    return ros_name.lstrip("/")


def cmd_sub(args):
    set_rcvbuf(args.rcvbuf)
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    PointCloud2, _, _ = types()

    def counted(clouds):
        # --count-width W: only clouds at most W points wide count towards --count.
        return sum(1 for c in clouds if not args.count_width or c["width"] <= args.count_width)

    before = udp_counters()
    start = time.monotonic()
    deadline = start + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    policies = [
        Policy.Reliability.BestEffort if args.best_effort else Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    if args.keep_all:
        policies.append(Policy.History.KeepAll)
        if args.max_samples:
            policies.append(Policy.ResourceLimits(max_samples=args.max_samples))
    else:
        policies.append(Policy.History.KeepLast(args.depth))
    qos = Qos(*policies)
    reader = DataReader(dp, Topic(dp, f"rt/{dds_name(args.topic)}", PointCloud2, qos=qos), qos=qos)
    while len(reader.get_matched_publications()) == 0:
        if time.monotonic() > deadline:
            fail("no writer matched")
        time.sleep(0.01)
    print("ready", file=sys.stderr, flush=True)
    matched_at = time.monotonic()
    end = None
    clouds = []
    while time.monotonic() < deadline:
        if end is not None and time.monotonic() > end:
            break
        if args.count and counted(clouds) >= args.count:
            break
        if args.never_take:
            time.sleep(0.01)
            if end is None:
                end = matched_at + (args.duration or args.timeout)
            continue
        for msg in reader.take(N=4):
            recv = time.time()
            if not clouds:
                print("first", file=sys.stderr, flush=True)
                if args.duration:
                    end = time.monotonic() + args.duration
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            c = {
                "recv": recv,
                "stamp": stamp,
                "width": msg.width,
                "data_len": len(msg.data),
                "frame_id": msg.header.frame_id,
            }
            if args.check != "none":
                c["mismatches"] = check_cloud(msg, args.check, args.grid_total)
            clouds.append(c)
            if args.take_delay:
                time.sleep(args.take_delay)
        time.sleep(0.001)
    out = {
        "clouds": clouds,
        "rcvbuf": args.rcvbuf,
        "udp_before": before,
        "udp_after": udp_counters(),
        "listened": time.monotonic() - matched_at,
    }
    if args.count and counted(clouds) < args.count:
        fail(f"received {counted(clouds)} of {args.count} clouds", **out)
    print(json.dumps(out))


def reliable_qos():
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def cmd_diag(args):
    """Waits for a /diagnostics status named --name at --level with --contains in its message."""
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    _, DiagnosticArray, _ = types()
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    qos = reliable_qos()
    reader = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray, qos=qos), qos=qos)
    last = None
    if args.duration:
        # Collect every status named --name (or all) for --duration s after the first message.
        seen, end = [], None
        while time.monotonic() < deadline and (end is None or time.monotonic() < end):
            for msg in reader.take(N=10):
                ticking = any(s.name.endswith(": timing") and s.level != 3 for s in msg.status)
                if end is None and not ticking:
                    continue  # start the window at the first tick (the first step can be slow)
                if end is None:
                    end = time.monotonic() + args.duration
                seen.append(
                    {
                        s.name: {"level": s.level, "message": s.message, "values": {kv.key: kv.value for kv in s.values}}
                        for s in msg.status
                    }
                )
            time.sleep(0.02)
        print(json.dumps(seen))
        return
    while time.monotonic() < deadline:
        for msg in reader.take(N=10):
            for s in msg.status:
                if s.name != args.name:
                    continue
                last = {
                    "level": s.level,
                    "message": s.message,
                    "values": {kv.key: kv.value for kv in s.values},
                }
                if s.level == args.level and args.contains in s.message:
                    print(json.dumps(last))
                    return
        time.sleep(0.02)
    fail(f"no {args.name!r} at level {args.level} with {args.contains!r}", last=last)


def cmd_clock(args):
    """Samples /clock (best effort, as rclcpp's ClockQoS) for --duration s after the first one."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    _, _, Clock = types()
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1), Policy.DataRepresentation(use_cdrv0_representation=True))
    reader = DataReader(dp, Topic(dp, "rt/clock", Clock, qos=qos), qos=qos)
    samples = []
    end = None
    while time.monotonic() < deadline and (end is None or time.monotonic() < end):
        for msg in reader.take(N=10):
            if end is None:
                end = time.monotonic() + args.duration
            samples.append([time.monotonic(), msg.clock.sec + msg.clock.nanosec * 1e-9])
        time.sleep(0.002)
    if not samples:
        fail("no /clock")
    print(json.dumps({"samples": samples}))


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("sub")
    s.add_argument("--topic", default="/otm_sim/material_points")
    s.add_argument("--best-effort", action="store_true")
    s.add_argument("--rcvbuf", default="default")
    s.add_argument("--keep-all", action="store_true")
    s.add_argument("--max-samples", type=int, default=0)
    s.add_argument("--depth", type=int, default=2)
    s.add_argument("--never-take", action="store_true")
    s.add_argument("--take-delay", type=float, default=0.0)
    s.add_argument("--count", type=int, default=0)
    s.add_argument("--count-width", type=int, default=0)
    s.add_argument("--grid-total", type=int, default=0)
    s.add_argument("--duration", type=float, default=0.0)
    s.add_argument("--timeout", type=float, default=30.0)
    s.add_argument("--check", default="none", choices=["none", "grid", "index"])
    d = sub.add_parser("diag")
    d.add_argument("--name", default="")
    d.add_argument("--level", type=int, default=-1)
    d.add_argument("--duration", type=float, default=0.0)
    d.add_argument("--contains", default="")
    d.add_argument("--timeout", type=float, default=30.0)
    c = sub.add_parser("clock")
    c.add_argument("--duration", type=float, default=3.0)
    c.add_argument("--timeout", type=float, default=20.0)
    args = ap.parse_args()
    {"sub": cmd_sub, "diag": cmd_diag, "clock": cmd_clock}[args.cmd](args)


if __name__ == "__main__":
    main()
