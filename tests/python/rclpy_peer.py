"""A genuine ROS 2 peer: ROS 2 Jazzy's rclpy on rmw_fastrtps_cpp (Fast DDS), from the PyPI wheels
that tests/ros2/setup.sh installs into target/rosenv, with otm_msgs and simulation_interfaces
built from their interface files by the real rosidl toolchain. What each command does is what the
`ros2` CLI does through rclpy (`ros2 topic echo`, `ros2 param`, `ros2 service call`,
`ros2 topic info -v`), with the CLI's default QoS, printed as one JSON document.

Run only inside a loopback-only network namespace (tests/run_all.sh), with the environment of
target/rosenv/env. Exits non-zero with a message on timeout.

    rclpy_peer.py echo --topic /diagnostics --count 3 --timeout 20
    rclpy_peer.py params --node /otm_sim --ops '[["list"], ["get", ["kappa"]]]'
    rclpy_peer.py control --node /otm_sim --ops '[["set_state", 2], ["step", 3]]'
    rclpy_peer.py events --node /otm_sim --set kappa 0.02
    rclpy_peer.py graph --topic /otm_sim/material_points
    rclpy_peer.py hashes otm_msgs/msg/SolverStatus otm_msgs/srv/LoadScene
    rclpy_peer.py sub --rcvbuf 4MB --duration 5        # benches/ros.rs, part fastdds
"""

import argparse
import json
import math
import os
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy

from rcl_interfaces.msg import Parameter, ParameterValue, ParameterType, ParameterEvent
from rcl_interfaces.srv import DescribeParameters, GetParameters, GetParameterTypes, ListParameters
from rcl_interfaces.srv import SetParameters, SetParametersAtomically

from peer_common import descriptor_json


def fail(message):
    print(message, file=sys.stderr, flush=True)
    sys.exit(1)


def spin_until(node, done, deadline, what):
    """Spins `node` until `done()` holds; fails at the deadline naming `what`."""
    while not done():
        if time.monotonic() > deadline:
            fail(f"timed out waiting for {what}")
        rclpy.spin_once(node, timeout_sec=0.05)


# ---------------------------------------------------------------- echo (`ros2 topic echo`)
def msg_type(name):
    if name == "sensor_msgs/msg/PointCloud2":
        from sensor_msgs.msg import PointCloud2

        return PointCloud2
    if name == "diagnostic_msgs/msg/DiagnosticArray":
        from diagnostic_msgs.msg import DiagnosticArray

        return DiagnosticArray
    if name == "otm_msgs/msg/SolverStatus":
        from otm_msgs.msg import SolverStatus

        return SolverStatus
    if name == "rosgraph_msgs/msg/Clock":
        from rosgraph_msgs.msg import Clock

        return Clock
    fail(f"unknown type {name}")


def stamp(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def to_json(msg):
    t = type(msg).__name__
    if t == "PointCloud2":
        import numpy as np

        names = [f.name for f in msg.fields]
        n = msg.width * msg.height
        data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        cols = {}
        for f in msg.fields:
            if f.datatype == 7:  # FLOAT32
                rows = data.reshape(n, msg.point_step)[:, f.offset : f.offset + 4]
                cols[f.name] = np.ascontiguousarray(rows).view("<f4").ravel().astype(float).tolist()
        return {
            "stamp": stamp(msg.header),
            "frame_id": msg.header.frame_id,
            "height": msg.height,
            "width": msg.width,
            "is_bigendian": msg.is_bigendian,
            "point_step": msg.point_step,
            "row_step": msg.row_step,
            "data_len": len(msg.data),
            "fields": [[f.name, f.offset, f.datatype, f.count] for f in msg.fields],
            "names": names,
            "columns": cols,
        }
    if t == "DiagnosticArray":
        return {
            "stamp": stamp(msg.header),
            "status": {
                s.name: {
                    "level": s.level[0] if isinstance(s.level, bytes) else s.level,
                    "message": s.message,
                    "hardware_id": s.hardware_id,
                    "values": {kv.key: kv.value for kv in s.values},
                }
                for s in msg.status
            },
        }
    if t == "Clock":
        return {"clock": msg.clock.sec + msg.clock.nanosec * 1e-9}
    out = {}
    for k in msg.get_fields_and_field_types():
        v = getattr(msg, k)
        if k == "header":
            v = stamp(v)
        elif isinstance(v, float) and not math.isfinite(v):
            v = str(v)  # JSON has no inf/nan
        out[k] = v
    return out


def cmd_echo(args):
    """`ros2 topic echo TOPIC TYPE` with the CLI's default QoS (reliable, volatile, depth 10), or
    best effort with --best-effort; waits for `--count` messages."""
    deadline = time.monotonic() + args.timeout
    rclpy.init()
    node = Node("echo", start_parameter_services=False)
    qos = QoSProfile(
        depth=10,
        reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
        history=HistoryPolicy.KEEP_LAST,
    )
    got = []
    first = [None]

    def on_msg(m):
        if first[0] is None:
            first[0] = time.monotonic()
        got.append(to_json(m))

    node.create_subscription(msg_type(args.type), args.topic, on_msg, qos)
    started = time.monotonic()
    spin_until(node, lambda: len(got) >= args.count, deadline, f"{args.count} messages on {args.topic} (got {len(got)})")
    print(json.dumps({"messages": got, "first_after_s": first[0] - started}))


# ---------------------------------------------------------------- params (`ros2 param`)
TYPE_FIELD = {
    ParameterType.PARAMETER_BOOL: "bool_value",
    ParameterType.PARAMETER_INTEGER: "integer_value",
    ParameterType.PARAMETER_DOUBLE: "double_value",
    ParameterType.PARAMETER_STRING: "string_value",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
    ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
}


def value_from_json(v):
    """A ParameterValue from JSON as `ros2 param set` types its argument: bool, int, float, str,
    lists of one kind; {"type": T, "double_value": "nan"} for a raw one."""
    p = ParameterValue()
    if isinstance(v, dict):
        p.type = v["type"]
        for k, x in v.items():
            if k != "type":
                setattr(p, k, float(x) if k == "double_value" else x)
    elif isinstance(v, bool):
        p.type, p.bool_value = ParameterType.PARAMETER_BOOL, v
    elif isinstance(v, int):
        p.type, p.integer_value = ParameterType.PARAMETER_INTEGER, v
    elif isinstance(v, float):
        p.type, p.double_value = ParameterType.PARAMETER_DOUBLE, v
    elif isinstance(v, str):
        p.type, p.string_value = ParameterType.PARAMETER_STRING, v
    elif isinstance(v, list) and v and all(isinstance(x, float) for x in v):
        p.type, p.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, v
    elif isinstance(v, list) and all(isinstance(x, str) for x in v):
        p.type, p.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, v
    else:
        fail(f"cannot type {v!r}")
    return p


def value_to_json(p):
    if p.type == ParameterType.PARAMETER_NOT_SET:
        return None
    v = getattr(p, TYPE_FIELD[p.type])
    if hasattr(v, "tolist"):
        v = v.tolist()
    elif isinstance(v, (list, tuple)) or type(v).__name__ == "array":
        v = list(v)
    if isinstance(v, float) and not math.isfinite(v):
        v = str(v)
    return v


class Clients:
    """Service clients of one node, created on first use; every call bounded by the deadline."""

    def __init__(self, node, target, deadline):
        self.node, self.target, self.deadline = node, target, deadline
        self.clients = {}

    def call(self, srv_type, name, request):
        if name not in self.clients:
            c = self.node.create_client(srv_type, f"{self.target}/{name}")
            spin_until(self.node, c.service_is_ready, self.deadline, f"service {self.target}/{name}")
            self.clients[name] = c
        future = self.clients[name].call_async(request)
        spin_until(self.node, future.done, self.deadline, f"reply of {self.target}/{name}")
        return future.result()


def cmd_params(args):
    """`ros2 param list|get|set|describe` and the types service; one result per op."""
    deadline = time.monotonic() + args.timeout
    rclpy.init()
    node = Node("ros2param", start_parameter_services=False)
    c = Clients(node, args.node, deadline)
    out = []
    for op in json.loads(args.ops):
        kind = op[0]
        if kind == "list":
            prefixes = op[1] if len(op) > 1 else []
            r = c.call(ListParameters, "list_parameters", ListParameters.Request(prefixes=prefixes, depth=0))
            out.append({"names": list(r.result.names), "prefixes": list(r.result.prefixes)})
        elif kind == "get":
            r = c.call(GetParameters, "get_parameters", GetParameters.Request(names=op[1]))
            out.append([value_to_json(v) for v in r.values])
        elif kind == "types":
            r = c.call(GetParameterTypes, "get_parameter_types", GetParameterTypes.Request(names=op[1]))
            out.append(list(r.types))
        elif kind == "describe":
            r = c.call(DescribeParameters, "describe_parameters", DescribeParameters.Request(names=op[1]))
            out.append([descriptor_json(d) for d in r.descriptors])
        elif kind in ("set", "set_atomically"):
            params = [Parameter(name=n, value=value_from_json(v)) for n, v in op[1]]
            if kind == "set":
                r = c.call(SetParameters, "set_parameters", SetParameters.Request(parameters=params))
                # As `ros2 param set` prints it.
                out.append(
                    [
                        {
                            "successful": x.successful,
                            "reason": x.reason,
                            "cli": "Set parameter successful"
                            if x.successful
                            else "Setting parameter failed" + (f": {x.reason}" if x.reason else ""),
                        }
                        for x in r.results
                    ]
                )
            else:
                r = c.call(
                    SetParametersAtomically, "set_parameters_atomically", SetParametersAtomically.Request(parameters=params)
                )
                out.append({"successful": r.result.successful, "reason": r.result.reason})
        else:
            fail(f"unknown op {kind}")
    print(json.dumps(out))


# ---------------------------------------------------------------- control (simulation_interfaces)
def cmd_control(args):
    """`ros2 service call` of the simulation_interfaces services and ~/load_scene."""
    from simulation_interfaces.msg import SimulationState
    from simulation_interfaces.srv import GetSimulationState, ResetSimulation, SetSimulationState, StepSimulation
    from otm_msgs.srv import LoadScene

    deadline = time.monotonic() + args.timeout
    rclpy.init()
    node = Node("ros2service", start_parameter_services=False)
    c = Clients(node, args.node, deadline)
    out = []
    for op in json.loads(args.ops):
        kind = op[0]
        if kind == "get_state":
            r = c.call(GetSimulationState, "get_simulation_state", GetSimulationState.Request())
            out.append({"state": r.state.state, "result": r.result.result, "message": r.result.error_message})
        elif kind == "set_state":
            req = SetSimulationState.Request(state=SimulationState(state=op[1]))
            r = c.call(SetSimulationState, "set_simulation_state", req)
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "step":
            r = c.call(StepSimulation, "step_simulation", StepSimulation.Request(steps=op[1]))
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "reset":
            r = c.call(ResetSimulation, "reset_simulation", ResetSimulation.Request(scope=op[1]))
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "load":
            r = c.call(LoadScene, "load_scene", LoadScene.Request(scene=op[1]))
            out.append({f: getattr(r, f) for f in r.get_fields_and_field_types()})
        else:
            fail(f"unknown op {kind}")
    print(json.dumps(out))


# ---------------------------------------------------------------- parameter events
def cmd_events(args):
    """Subscribes to /parameter_events (the rclpy default QoS for it), sets one parameter once the
    node's event writer is matched, and prints the node's events until one carries the change."""
    deadline = time.monotonic() + args.timeout
    rclpy.init()
    node = Node("events", start_parameter_services=False)
    events = []

    def on_event(e):
        if e.node == args.node:
            events.append(
                {
                    "new": {p.name: value_to_json(p.value) for p in e.new_parameters},
                    "changed": {p.name: value_to_json(p.value) for p in e.changed_parameters},
                    "deleted": [p.name for p in e.deleted_parameters],
                }
            )

    from rclpy.qos import qos_profile_parameter_events

    sub = node.create_subscription(ParameterEvent, "/parameter_events", on_event, qos_profile_parameter_events)
    # Matched to the node's event writer: rclpy's graph API sees it with the node's name.
    spin_until(
        node,
        lambda: any(
            i.node_name == args.node.rsplit("/", 1)[-1] for i in node.get_publishers_info_by_topic("/parameter_events")
        ),
        deadline,
        f"a /parameter_events publisher of {args.node}",
    )
    spin_until(node, lambda: sub.get_publisher_count() > 0, deadline, "matching /parameter_events")
    name, value = args.set
    c = Clients(node, args.node, deadline)
    r = c.call(
        SetParameters, "set_parameters", SetParameters.Request(parameters=[Parameter(name=name, value=value_from_json(json.loads(value)))])
    )
    if not r.results[0].successful:
        fail(f"set {name}: {r.results[0].reason}")
    spin_until(node, lambda: any(name in e["changed"] for e in events), deadline, f"an event changing {name}")
    print(json.dumps(events))


# ---------------------------------------------------------------- graph (`ros2 topic info -v`)
def cmd_graph(args):
    """What `ros2 topic info -v TOPIC` and `ros2 node info` print, from rclpy's graph API; waits
    until the node is in the graph with at least `--min-publishers` publishers of the topic, then
    for `--settle` seconds more for any further one (a second writer would show up with it)."""
    deadline = time.monotonic() + args.timeout
    rclpy.init()
    node = Node("ros2topic", start_parameter_services=False)
    ns, name = args.node.rsplit("/", 1)
    ns = ns or "/"
    spin_until(
        node,
        lambda: (name, ns) in node.get_node_names_and_namespaces()
        and node.count_publishers(args.topic) >= args.min_publishers,
        deadline,
        f"node {args.node} and a publisher of {args.topic}",
    )
    settle = time.monotonic() + args.settle
    while time.monotonic() < settle:
        rclpy.spin_once(node, timeout_sec=0.05)

    def ep(i):
        return {
            "node_name": i.node_name,
            "node_namespace": i.node_namespace,
            "topic_type": i.topic_type,
            "topic_type_hash": str(i.topic_type_hash),
            "endpoint_gid": bytes(i.endpoint_gid).hex(),
            "reliability": int(i.qos_profile.reliability),
            "durability": int(i.qos_profile.durability),
        }

    print(
        json.dumps(
            {
                "count_publishers": node.count_publishers(args.topic),
                "count_subscribers": node.count_subscribers(args.topic),
                "publishers": [ep(i) for i in node.get_publishers_info_by_topic(args.topic)],
                "node_publishers": sorted(
                    [n, t] for n, t in node.get_publisher_names_and_types_by_node(name, ns)
                ),
                "node_services": sorted([n, t] for n, t in node.get_service_names_and_types_by_node(name, ns)),
            }
        )
    )


# ---------------------------------------------------------------- sub (benches/ros.rs, fastdds part)
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_big_rcvbuf</transport_id>
      <type>UDPv4</type>
      <receiveBufferSize>{size}</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="big_rcvbuf" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_big_rcvbuf</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


def udp_counters():
    """Udp: line of /proc/net/snmp (per network namespace) as a dict."""
    try:
        lines = [l.split() for l in open("/proc/net/snmp") if l.startswith("Udp:")]
        return {k: int(v) for k, v in zip(lines[0][1:], lines[1][1:])}
    except (OSError, IndexError, ValueError):
        return {}


def index_mismatches(msg):
    """benches/ros.rs's pattern: x = i % 65536, the other five fields 1..5 (4096 points checked)."""
    import numpy as np

    n = msg.width * msg.height
    if len(msg.data) != n * msg.point_step or msg.point_step != 24:
        return n
    a = np.frombuffer(bytes(msg.data), dtype="<f4").reshape(n, 6)
    i = np.unique(np.linspace(0, n - 1, 4096).astype(np.int64)) if n > 4096 else np.arange(n)
    want = np.column_stack([i % 65536] + [np.full(len(i), k) for k in range(1, 6)]).astype("<f4")
    return int(np.count_nonzero(np.any(a[i] != want, axis=1)))


def cmd_sub(args):
    """The delivery bench's subscriber on Fast DDS (rclpy, keep last `--depth`): listens
    `--duration` s after its first cloud; the same JSON as cloud_peer.py sub. `--rcvbuf SIZE`
    (bytes, or 4MB) loads a Fast DDS XML profile whose UDPv4 transport asks for that socket receive
    buffer (the README's remedy for Fast DDS users); `default` leaves Fast DDS's defaults."""
    if args.rcvbuf != "default":
        size = args.rcvbuf
        if size.upper().endswith("MB"):
            size = str(int(float(size[:-2]) * 1_000_000))
        path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"otm_fastdds_{os.getpid()}.xml")
        with open(path, "w") as f:
            f.write(FASTDDS_PROFILE.format(size=size))
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    before = udp_counters()
    deadline = time.monotonic() + args.timeout
    rclpy.init()
    node = Node("bench_sub", start_parameter_services=False)
    from sensor_msgs.msg import PointCloud2

    qos = QoSProfile(
        depth=args.depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
        history=HistoryPolicy.KEEP_LAST,
    )
    clouds = []
    end = [None]

    def on_cloud(msg):
        recv = time.time()
        if end[0] is None:
            end[0] = time.monotonic() + args.duration
        clouds.append(
            {
                "recv": recv,
                "stamp": stamp(msg.header),
                "width": msg.width,
                "data_len": len(msg.data),
                "frame_id": msg.header.frame_id,
                "mismatches": index_mismatches(msg),
            }
        )

    sub = node.create_subscription(PointCloud2, args.topic, on_cloud, qos)
    spin_until(node, lambda: sub.get_publisher_count() > 0, deadline, "a cloud publisher")
    matched_at = time.monotonic()
    while time.monotonic() < deadline and (end[0] is None or time.monotonic() < end[0]):
        rclpy.spin_once(node, timeout_sec=0.01)
    print(
        json.dumps(
            {
                "clouds": clouds,
                "rcvbuf": args.rcvbuf,
                "udp_before": before,
                "udp_after": udp_counters(),
                "listened": time.monotonic() - matched_at,
            }
        )
    )


# ---------------------------------------------------------------- hashes
def cmd_hashes(args):
    """The RIHS01 type hashes rosidl generated for each `pkg/msg|srv/Type`: the type description
    files rosidl_generator_type_description installs (share/PKG/msg/Type.json), found through the
    ament index as ROS 2 finds them."""
    from ament_index_python.packages import get_package_share_directory

    out = {}
    for t in args.types:
        pkg, kind, name = t.split("/")
        path = os.path.join(get_package_share_directory(pkg), kind, f"{name}.json")
        with open(path) as f:
            d = json.load(f)
        hashes = {h["type_name"]: h["hash_string"] for h in d["type_hashes"]}
        out[t] = hashes[t]
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("echo")
    p.add_argument("--topic", required=True)
    p.add_argument("--type", required=True)
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--best-effort", action="store_true")
    p.add_argument("--timeout", type=float, default=20)
    p = sub.add_parser("params")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--ops", required=True)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("control")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--ops", required=True)
    p.add_argument("--timeout", type=float, default=60)
    p = sub.add_parser("events")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--set", nargs=2, required=True, metavar=("NAME", "JSON_VALUE"))
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("graph")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--topic", required=True)
    p.add_argument("--min-publishers", type=int, default=1)
    p.add_argument("--settle", type=float, default=2.0)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("sub")
    p.add_argument("--topic", default="/otm_sim/material_points")
    p.add_argument("--rcvbuf", default="default")
    p.add_argument("--best-effort", action="store_true")
    p.add_argument("--depth", type=int, default=2)
    p.add_argument("--duration", type=float, default=5)
    p.add_argument("--timeout", type=float, default=25)
    p = sub.add_parser("hashes")
    p.add_argument("types", nargs="+")
    args = ap.parse_args()
    # Each command NAME is the function cmd_NAME.
    globals()[f"cmd_{args.cmd}"](args)


if __name__ == "__main__":
    main()
