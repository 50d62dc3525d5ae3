"""An independent ROS 2 peer on Eclipse Cyclone DDS's Python binding, speaking the ROS 2 wire
conventions as rmw_cyclonedds_cpp does: topics `rt/<name>`, types `pkg::msg::dds_::Type_`,
services `rq/<name>Request` / `rr/<name>Reply` with the 16-byte `{uint64 client_guid; int64 seq}`
header in front of the CDR body (replies are matched on that header, as rmw_cyclonedds does).

Every command prints one JSON document on stdout and exits non-zero on timeout. Run only inside a
loopback-only network namespace (tests/run_all.sh).

    ros_peer.py diagnostics --timeout 20
    ros_peer.py cloud --topic /otm_sim/material_points --count 3 --timeout 20
    ros_peer.py params --node /otm_sim --ops '[["list", [], 0], ["get", ["kappa"]]]'
    ros_peer.py malformed --node /otm_sim
    ros_peer.py status --topic /otm_sim/status --count 3
    ros_peer.py graph --node otm_sim --namespace / --min-readers 11
    ros_peer.py topics --wait 5
"""

import argparse
import json
import os
import struct
import sys
import time
import types
from dataclasses import dataclass

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, int64, sequence, uint8, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from peer_common import descriptor_json


# The messages (ROS 2 Jazzy layouts): tests/python/ros_idl.py.
from ros_idl import (  # noqa: F401 (the other peers import them from here too)
    Time,
    Header,
    PointField,
    PointCloud2,
    KeyValue,
    DiagnosticStatus,
    DiagnosticArray,
    ParameterValue,
    Parameter,
    ParameterEvent,
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
    ListParametersResult,
    SimResult,
    SimulationState,
    SolverStatus,
    Gid,
    NodeEntitiesInfo,
    ParticipantEntitiesInfo,
    Clock,
    Log,
)


# Service requests and replies as rmw_cyclonedds puts them on the wire: the header first.
def idl_struct(class_name, typename, fields):
    """An IdlStruct class built at run time with an explicit DDS type name."""

    def body(ns):
        ns["__annotations__"] = dict(fields)

    return dataclass(types.new_class(class_name, (IdlStruct,), {"typename": typename}, body))


def srv(pkg, name, req_fields, resp_fields):
    header = {"client_guid": uint64, "seq": int64}
    req = idl_struct(f"{name}_Request", f"{pkg}::srv::dds_::{name}_Request_", {**header, **req_fields})
    resp = idl_struct(f"{name}_Response", f"{pkg}::srv::dds_::{name}_Response_", {**header, **resp_fields})
    return req, resp


RCL = "rcl_interfaces"
SERVICES = {
    "list_parameters": srv(
        RCL, "ListParameters", {"prefixes": sequence[str], "depth": uint64}, {"result": ListParametersResult}
    ),
    "get_parameters": srv(RCL, "GetParameters", {"names": sequence[str]}, {"values": sequence[ParameterValue]}),
    "get_parameter_types": srv(RCL, "GetParameterTypes", {"names": sequence[str]}, {"types": sequence[uint8]}),
    "describe_parameters": srv(
        RCL, "DescribeParameters", {"names": sequence[str]}, {"descriptors": sequence[ParameterDescriptor]}
    ),
    "set_parameters": srv(
        RCL, "SetParameters", {"parameters": sequence[Parameter]}, {"results": sequence[SetParametersResult]}
    ),
    "set_parameters_atomically": srv(
        RCL, "SetParametersAtomically", {"parameters": sequence[Parameter]}, {"result": SetParametersResult}
    ),
    "get_simulation_state": srv(
        "simulation_interfaces",
        "GetSimulationState",
        {"structure_needs_at_least_one_member": uint8},
        {"state": SimulationState, "result": SimResult},
    ),
    "set_simulation_state": srv(
        "simulation_interfaces", "SetSimulationState", {"state": SimulationState}, {"result": SimResult}
    ),
    "reset_simulation": srv("simulation_interfaces", "ResetSimulation", {"scope": uint8}, {"result": SimResult}),
    "step_simulation": srv("simulation_interfaces", "StepSimulation", {"steps": uint64}, {"result": SimResult}),
    "load_scene": srv("otm_msgs", "LoadScene", {"scene": str}, {"success": bool, "message": str}),
}

RELIABLE = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
    # XCDR1, as rmw_cyclonedds writes: a Cyclone writer offering XCDR2 does not match a reader that
    # (like RustDDS's, and like every ROS 2 RMW's) does not list XCDR2.
    Policy.DataRepresentation(use_cdrv0_representation=True),
)


def fail(message):
    print(json.dumps({"error": message}))
    sys.exit(1)


def dds_name(ros_name):
    return ros_name.lstrip("/")


def value_to_wire(v):
    """A JSON value typed as ROS 2 types it: bool, int, float, str, or a list of one of them."""
    if isinstance(v, dict):  # {"type": n, ...} passes through (wrong types, NaN)
        v = dict(v)
        if isinstance(v.get("double_value"), str):
            v["double_value"] = float(v["double_value"])
        return ParameterValue(**v)
    if isinstance(v, bool):
        return ParameterValue(type=1, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=2, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=3, double_value=v)
    if isinstance(v, str):
        return ParameterValue(type=4, string_value=v)
    if isinstance(v, list) and v and isinstance(v[0], float):
        return ParameterValue(type=8, double_array_value=v)
    if isinstance(v, list) and v and isinstance(v[0], int):
        return ParameterValue(type=7, integer_array_value=v)
    if isinstance(v, list) and v and isinstance(v[0], str):
        return ParameterValue(type=9, string_array_value=v)
    raise ValueError(f"cannot type {v!r}")


def value_from_wire(v):
    return {
        0: None,
        1: v.bool_value,
        2: v.integer_value,
        3: v.double_value,
        4: v.string_value,
        5: list(v.byte_array_value),
        6: list(v.bool_array_value),
        7: list(v.integer_array_value),
        8: list(v.double_array_value),
        9: list(v.string_array_value),
    }.get(v.type, f"<type {v.type}>")


class Client:
    """One service client: a reply reader, then a request writer, then wait for the match."""

    def __init__(self, dp, service, kind, deadline):
        req_t, resp_t = SERVICES[kind]
        self.req_t, self.resp_t = req_t, resp_t
        name = dds_name(service)
        self.reader = DataReader(dp, Topic(dp, f"rr/{name}Reply", resp_t, qos=RELIABLE), qos=RELIABLE)
        self.writer = DataWriter(dp, Topic(dp, f"rq/{name}Request", req_t, qos=RELIABLE), qos=RELIABLE)
        # The client_guid: any 64-bit value unique to this client (rmw_cyclonedds uses the
        # writer's instance handle).
        self.guid = int.from_bytes(os.urandom(8), "little")
        self.seq = 0
        self.deadline = deadline
        while len(self.writer.get_matched_subscriptions()) == 0:
            if time.monotonic() > deadline:
                fail(f"no server for {service}")
            time.sleep(0.02)

    def call(self, **body):
        self.seq += 1
        self.writer.write(self.req_t(client_guid=self.guid, seq=self.seq, **body))
        while time.monotonic() < self.deadline:
            for s in self.reader.take(N=10):
                if getattr(s, "client_guid", None) == self.guid and s.seq == self.seq:
                    return s
            time.sleep(0.005)
        fail(f"no reply to seq {self.seq} guid {self.guid:x}")


def cmd_params(args):
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = args.node
    clients = {}

    def client(kind):
        if kind not in clients:
            clients[kind] = Client(dp, f"{node}/{kind}", kind, deadline)
        return clients[kind]

    out = []
    for op in json.loads(args.ops):
        kind = op[0]
        if kind == "list":
            r = client("list_parameters").call(prefixes=op[1], depth=op[2])
            out.append({"names": list(r.result.names), "prefixes": list(r.result.prefixes)})
        elif kind == "get":
            r = client("get_parameters").call(names=op[1])
            out.append([value_from_wire(v) for v in r.values])
        elif kind == "types":
            r = client("get_parameter_types").call(names=op[1])
            out.append(list(r.types))
        elif kind == "describe":
            r = client("describe_parameters").call(names=op[1])
            out.append([descriptor_json(d) for d in r.descriptors])
        elif kind in ("set", "set_atomically"):
            params = [Parameter(name=n, value=value_to_wire(v)) for n, v in op[1]]
            if kind == "set":
                r = client("set_parameters").call(parameters=params)
                out.append([{"successful": x.successful, "reason": x.reason} for x in r.results])
            else:
                r = client("set_parameters_atomically").call(parameters=params)
                out.append({"successful": r.result.successful, "reason": r.result.reason})
        elif kind == "get_state":
            r = client("get_simulation_state").call(structure_needs_at_least_one_member=0)
            out.append({"state": r.state.state, "result": r.result.result})
        elif kind == "set_state":
            r = client("set_simulation_state").call(state=SimulationState(state=op[1]))
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "reset":
            r = client("reset_simulation").call(scope=op[1] if len(op) > 1 else 0)
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "step":
            r = client("step_simulation").call(steps=op[1])
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "load":
            r = client("load_scene").call(scene=op[1])
            out.append({"success": r.success, "message": r.message})
        elif kind == "hammer":
            # Set and get for op[1] seconds; every call must be answered (Client.call fails on a
            # missing reply).
            # Returns the number of round trips and the CLOCK_MONOTONIC interval (system-wide, so
            # comparable with other peers' receive times) during which the load ran.
            start = time.monotonic()
            end = start + op[1]
            n = 0
            while time.monotonic() < end:
                v = 0.001 * (n % 100)
                r = client("set_parameters").call(parameters=[Parameter(name="kappa", value=value_to_wire(v))])
                if not r.results[0].successful:
                    fail(f"set kappa {v} rejected: {r.results[0].reason}")
                client("get_parameters").call(names=["kappa", "rate_hz"])
                n += 2
            out.append({"round_trips": n, "start": start, "end": time.monotonic()})
        elif kind == "sleep_until_changed":
            # Poll get_parameters until the value differs from op[2] (bounded by the deadline).
            while True:
                r = client("get_parameters").call(names=[op[1]])
                v = value_from_wire(r.values[0])
                if v != op[2]:
                    out.append(v)
                    break
                time.sleep(0.05)
        else:
            fail(f"unknown op {kind}")
    print(json.dumps(out))


def cmd_diagnostics(args):
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    # `ros2 topic echo /diagnostics` with the publisher's (reliable, volatile) QoS.
    reader = DataReader(dp, Topic(dp, f"rt/{dds_name(args.topic)}", DiagnosticArray, qos=RELIABLE), qos=RELIABLE)
    want = set(args.require or [])
    seen = {}
    # With --collect: once every required status was seen, keep receiving for that many seconds
    # and return every message's statuses with its CLOCK_MONOTONIC receive time.
    samples = []
    collect_until = None
    while time.monotonic() < deadline:
        for msg in reader.take(N=10):
            if collect_until is not None:
                samples.append(
                    {"recv": time.monotonic(), "status": {s.name: {kv.key: kv.value for kv in s.values} for s in msg.status}}
                )
            for s in msg.status:
                if args.hardware_id and s.hardware_id != args.hardware_id:
                    continue
                seen[s.name] = {
                    "level": s.level,
                    "message": s.message,
                    "hardware_id": s.hardware_id,
                    "values": {kv.key: kv.value for kv in s.values},
                    "stamp": msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                }
        if want and want.issubset(seen):
            if args.collect is None:
                print(json.dumps(seen))
                return
            if collect_until is None:
                collect_until = time.monotonic() + args.collect
            elif time.monotonic() >= collect_until:
                print(json.dumps({"last": seen, "samples": samples}))
                return
        if not want and seen:
            print(json.dumps(seen))
            return
        time.sleep(0.02)
    fail(f"diagnostics seen: {sorted(seen)}; wanted {sorted(want)}")


def decode_cloud(msg):
    fields = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    data = bytes(msg.data)
    cols = {}
    for name, offset, datatype, _count in fields:
        if datatype != 7:
            continue
        cols[name] = [
            struct.unpack_from("<f", data, i * msg.point_step + offset)[0] for i in range(msg.width * msg.height)
        ]
    return fields, cols


def cmd_cloud(args):
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    qos = RELIABLE if not args.best_effort else Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(2))
    reader = DataReader(dp, Topic(dp, f"rt/{dds_name(args.topic)}", PointCloud2, qos=qos), qos=qos)
    clouds = []
    while time.monotonic() < deadline and len(clouds) < args.count:
        for msg in reader.take(N=5):
            fields, cols = decode_cloud(msg)
            clouds.append(
                {
                    "stamp": msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                    "frame_id": msg.header.frame_id,
                    "height": msg.height,
                    "width": msg.width,
                    "is_bigendian": msg.is_bigendian,
                    "point_step": msg.point_step,
                    "row_step": msg.row_step,
                    "data_len": len(msg.data),
                    "fields": fields,
                    "columns": cols,
                }
            )
        time.sleep(0.005)
    if len(clouds) < args.count:
        fail(f"received {len(clouds)} of {args.count} clouds")
    if args.out:
        # Large results go to a file: a pipe's buffer would block the peer before it exits.
        with open(args.out, "w") as f:
            json.dump(clouds, f)
        print(json.dumps({"out": args.out, "count": len(clouds)}))
    else:
        print(json.dumps(clouds))


def cmd_status(args):
    """Collect `count` otm_msgs/SolverStatus messages from `topic`."""
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    reader = DataReader(dp, Topic(dp, f"rt/{dds_name(args.topic)}", SolverStatus, qos=RELIABLE), qos=RELIABLE)
    out = []
    while time.monotonic() < deadline and len(out) < args.count:
        for m in reader.take(N=10):
            out.append(
                {
                    k: getattr(m, k)
                    for k in (
                        "sim_time",
                        "step",
                        "dt",
                        "dt_limit_diffusive",
                        "dt_limit_advective",
                        "dt_limit_displacement",
                        "dt_limit_wall",
                        "dt_limited_by",
                        "substeps",
                        "kappa",
                        "node_count",
                        "point_count",
                        "total_mass",
                        "mass_injected",
                        "mass_removed",
                        "mass_decayed",
                        "mass_drift",
                        "spill_ratio",
                        "nodes_projected",
                        "real_time_factor",
                        "tick_rate",
                        "short_ticks",
                        "late_ticks",
                        "paused",
                        "accuracy",
                    )
                }
            )
        time.sleep(0.005)
    if len(out) < args.count:
        fail(f"received {len(out)} of {args.count} status messages")
    # JSON has no inf: the limits that do not apply are inf.
    for m in out:
        for k, v in m.items():
            if isinstance(v, float) and v != v or v in (float("inf"), float("-inf")):
                m[k] = str(v)
    print(json.dumps(out[: args.count]))


def guid_bytes(key):
    return bytes(key.bytes) if hasattr(key, "bytes") else bytes(key)


def cmd_graph(args):
    """What `ros2 node info` sees of a node: its ros_discovery_info entry (rmw_dds_common), with
    each reader and writer GID mapped to its DDS topic through DDS discovery (the builtin
    DCPSSubscription / DCPSPublication topics). Waits until the entry lists at least
    `--min-readers` readers whose topics are known."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription

    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    info = DataReader(dp, Topic(dp, "ros_discovery_info", ParticipantEntitiesInfo, qos=qos), qos=qos)
    subs = BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
    pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    readers, writers = {}, {}
    entry = None
    while time.monotonic() < deadline:
        for s in subs.take(N=200):
            readers[guid_bytes(s.key)] = s.topic_name
        for p in pubs.take(N=200):
            writers[guid_bytes(p.key)] = p.topic_name
        for m in info.take(N=20):
            for n in m.node_entities_info_seq:
                if n.node_name == args.node and n.node_namespace == args.namespace:
                    entry = n
        if entry is not None:
            rd = [readers.get(bytes(g.data)) for g in entry.reader_gid_seq]
            wr = [writers.get(bytes(g.data)) for g in entry.writer_gid_seq]
            if len([t for t in rd if t]) >= args.min_readers and None not in rd:
                print(json.dumps({"readers": sorted(rd), "writers": sorted(t for t in wr if t)}))
                return
        time.sleep(0.05)
    if entry is None:
        fail(f"no ros_discovery_info entry for {args.namespace} {args.node}")
    rd = [readers.get(bytes(g.data)) for g in entry.reader_gid_seq]
    fail(f"node entry readers: {rd}")


def cmd_topics(args):
    """The DDS topic names of every writer discovered within `--wait` seconds."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication

    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    names = set()
    end = time.monotonic() + args.wait
    while time.monotonic() < end:
        for p in pubs.take(N=200):
            names.add(p.topic_name)
        if args.until and set(args.until) <= names:
            break
        time.sleep(0.05)
    print(json.dumps(sorted(names)))


def cmd_events(args):
    """Collect /parameter_events for a node until `count` events arrived."""
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    reader = DataReader(dp, Topic(dp, "rt/parameter_events", ParameterEvent, qos=RELIABLE), qos=RELIABLE)
    # Signal readiness once the node's writers are matched (ros2-client's own and the node's);
    # the caller then makes the changes.
    settle = time.monotonic() + 10
    while len(reader.get_matched_publications()) < (2 if time.monotonic() < settle else 1):
        if time.monotonic() > deadline:
            fail("no /parameter_events writer")
        time.sleep(0.02)
    print("ready", file=sys.stderr, flush=True)
    events = []
    while time.monotonic() < deadline and len(events) < args.count:
        for e in reader.take(N=10):
            if e.node == args.node:
                events.append({p.name: value_from_wire(p.value) for p in e.changed_parameters})
        time.sleep(0.01)
    if len(events) < args.count:
        fail(f"received {len(events)} of {args.count} events: {events}")
    print(json.dumps(events))


def cmd_malformed(args):
    """Sends garbage to every parameter service, then checks the node still answers."""
    deadline = time.monotonic() + args.timeout
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    payloads = [
        b"\x01\x02\x03",  # shorter than the Cyclone header
        struct.pack("<Qq", 7, 1),  # header only, no body
        struct.pack("<QqI", 7, 2, 0x7FFFFFFF) + b"ab",  # string count far past the end
        struct.pack("<QqI", 7, 3, 5) + b"ab",  # sequence of 5 names, 2 bytes follow
        os.urandom(64),
        b"\xff" * 40,
    ]
    sent = 0
    for i, p in enumerate(payloads):
        # One participant per shape: each raw shape is its own IDL type of the same type name.
        dp = DomainParticipant(domain)
        n = len(p)
        for kind in ("get_parameters", "set_parameters", "set_parameters_atomically", "list_parameters"):
            req_t, _ = SERVICES[kind]
            fields = {"raw": array[uint8, n]}
            raw_t = idl_struct(f"Raw{i}{kind}", req_t.__idl_typename__, fields)
            w = DataWriter(dp, Topic(dp, f"rq/{dds_name(args.node)}/{kind}Request", raw_t, qos=RELIABLE), qos=RELIABLE)
            while len(w.get_matched_subscriptions()) == 0:
                if time.monotonic() > deadline:
                    fail(f"no server for {kind}")
                time.sleep(0.02)
            w.write(raw_t(raw=list(p)))
            sent += 1
    # The node must still answer correctly.
    dp = DomainParticipant(domain)
    c = Client(dp, f"{args.node}/get_parameters", "get_parameters", deadline)
    r = c.call(names=["kappa", "frame_id"])
    print(json.dumps({"sent": sent, "after": [value_from_wire(v) for v in r.values]}))


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("params")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--ops", required=True)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("diagnostics")
    p.add_argument("--topic", default="/diagnostics")
    p.add_argument("--require", nargs="*")
    p.add_argument("--hardware-id")
    p.add_argument("--collect", type=float, help="then keep receiving for this many seconds")
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("cloud")
    p.add_argument("--topic", default="/otm_sim/material_points")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--best-effort", action="store_true")
    p.add_argument("--out", help="write the clouds to this JSON file")
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("events")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("status")
    p.add_argument("--topic", default="/otm_sim/status")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("graph")
    p.add_argument("--node", default="otm_sim")
    p.add_argument("--namespace", default="/")
    p.add_argument("--min-readers", type=int, default=1)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("topics")
    p.add_argument("--wait", type=float, default=5)
    p.add_argument("--until", nargs="*", help="stop as soon as these DDS topics have writers")
    p = sub.add_parser("malformed")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--timeout", type=float, default=60)
    args = ap.parse_args()
    # Each command NAME is the function cmd_NAME.
    globals()[f"cmd_{args.cmd}"](args)


if __name__ == "__main__":
    main()
