"""A Cyclone DDS subscriber for `otm_sim replay`, speaking the ROS 2 conventions (topics
`rt/<name>`, types `pkg::msg::dds_::Type_`, XCDR1), as `ros2 topic echo` would: it records every
message of the given topics with its arrival time (monotonic clock) and the publishers it matched
(type name and QoS as discovery announced them), until each topic has its count or the timeout.

    replay_sub.py --out FILE --timeout 20 /otm_sim/material_points=10 /otm_sim/status=10 /clock=0

Values are summarised by bag_common.summarize, exactly as the bag readers summarise the recorded
messages, so that the test compares them as they are. Writes JSON to FILE; exits 1 on timeout
(still writing what it got). Run only inside a loopback-only network namespace (tests/run_all.sh).
"""

import argparse
import json
import os
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from bag_common import summarize
from ros_idl import Clock, DiagnosticArray, PointCloud2, SolverStatus


# The ROS type each topic of the live node carries.
TYPES = {
    "/otm_sim/material_points": ("sensor_msgs/msg/PointCloud2", PointCloud2),
    "/otm_sim/nodes": ("sensor_msgs/msg/PointCloud2", PointCloud2),
    "/otm_sim/status": ("otm_msgs/msg/SolverStatus", SolverStatus),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray),
    "/clock": ("rosgraph_msgs/msg/Clock", Clock),
}


def reader_qos(reliable):
    """`ros2 topic echo`-like: reliable (or best effort for /clock), deep enough that a slow poll
    never loses a sample from the reader cache; XCDR1 as every ROS 2 RMW."""
    reliability = (
        Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1))
        if reliable
        else Policy.Reliability.BestEffort
    )
    return Qos(
        reliability,
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1000),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def policy_names(qos):
    """The reliability, durability and history of a discovered endpoint's QoS, named as rosbag2
    names them (`reliable`, `transient_local`, `keep_last`)."""
    out = {}
    for p in qos:
        # repr: Policy.<Scope>.<Kind> or Policy.<Scope>.<Kind>(args)
        kind = repr(p).split("(")[0].split(".")[-1]
        snake = "".join("_" + c.lower() if c.isupper() else c for c in kind).lstrip("_")
        if p.__scope__ in ("Reliability", "Durability", "History"):
            out[p.__scope__.lower()] = snake
        if kind == "KeepLast":
            out["depth"] = p.depth
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--timeout", type=float, default=20)
    ap.add_argument("topics", nargs="+", help="TOPIC=COUNT")
    args = ap.parse_args()
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))

    readers = {}
    need = {}
    for spec in args.topics:
        topic, count = spec.rsplit("=", 1)
        ros_type, idl = TYPES[topic]
        qos = reader_qos(reliable=topic != "/clock")
        readers[topic] = (ros_type, DataReader(dp, Topic(dp, "rt" + topic, idl, qos=qos), qos=qos))
        need[topic] = int(count)

    received = {t: [] for t in readers}
    publishers = {t: [] for t in readers}
    while time.monotonic() < deadline:
        for topic, (ros_type, reader) in readers.items():
            for msg in reader.take(N=100):
                received[topic].append({"t": time.monotonic(), "value": summarize(ros_type, msg)})
        if all(len(received[t]) >= n for t, n in need.items()):
            break
        time.sleep(0.002)

    for topic, (_, reader) in readers.items():
        for h in reader.get_matched_publications():
            try:
                ep = reader.get_matched_publication_data(h)
            except Exception as e:  # a writer gone meanwhile
                publishers[topic].append({"error": str(e)})
                continue
            publishers[topic].append(
                {"topic_name": ep.topic_name, "type_name": ep.type_name, "qos": policy_names(ep.qos)}
            )

    done = all(len(received[t]) >= n for t, n in need.items())
    with open(args.out, "w") as f:
        json.dump({"complete": done, "received": received, "publishers": publishers}, f)
    if not done:
        print(
            "timeout: received " + ", ".join(f"{t} {len(received[t])}/{n}" for t, n in need.items()),
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
