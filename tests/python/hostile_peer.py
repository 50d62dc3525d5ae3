"""A hostile and careless ROS 2 peer on Eclipse Cyclone DDS's Python binding, with the
rmw_cyclonedds_cpp wire conventions of ros_peer.py (whose types and clients it reuses).

Every command prints one JSON document on stdout and exits non-zero on a missing reply. Run only
inside a loopback-only network namespace (tests/run_all.sh).

    hostile_peer.py calls --node /otm_sim --ops '[["get_many", 1500], ["load", "/dev/zero"]]'
    hostile_peer.py rosout --subscribers 5 --min 21 --timeout 30
    hostile_peer.py diag --require "recorder" --timeout 20
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import ros_peer as rp  # noqa: E402
from ros_idl import Log  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl.types import uint8  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


def domain():
    return int(os.environ.get("ROS_DOMAIN_ID", "0"))


def cmd_calls(args):
    """Service calls in order, each answered within the deadline (else exit 1). Ops:
    ["get_many", n]       get_parameters of n names ("frame_id" repeated): size of the reply
    ["get", [names]]      get_parameters
    ["load", path]        load_scene (path "x*N" means N characters of x under /tmp)
    ["step", n]           step_simulation
    ["set_state", s]      set_simulation_state
    ["reset", scope]      reset_simulation
    ["set", name, value]  set_parameters of one value
    ["send_step", n]      send a step request and do not wait (its reply comes with "wait_step")
    ["wait_step"]         the reply to the last send_step
    ["get_state"]         get_simulation_state
    """
    deadline = time.monotonic() + args.timeout
    dp = DomainParticipant(domain())
    clients = {}

    def client(kind):
        if kind not in clients:
            clients[kind] = rp.Client(dp, f"{args.node}/{kind}", kind, deadline)
        return clients[kind]

    out = []
    pending = None
    for op in json.loads(args.ops):
        kind = op[0]
        t0 = time.monotonic()
        if kind == "get_many":
            r = client("get_parameters").call(names=["frame_id"] * op[1])
            vals = [rp.value_from_wire(v) for v in r.values]
            out.append({"count": len(vals), "distinct": sorted(set(map(str, vals)))})
        elif kind == "get":
            r = client("get_parameters").call(names=op[1])
            out.append([rp.value_from_wire(v) for v in r.values])
        elif kind == "load":
            path = op[1]
            if path.startswith("x*"):
                path = "/tmp/" + "x" * int(path[2:])
            r = client("load_scene").call(scene=path)
            out.append({"success": r.success, "message": r.message})
        elif kind == "step":
            r = client("step_simulation").call(steps=op[1])
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "send_step":
            c = client("step_simulation")
            c.seq += 1
            c.writer.write(c.req_t(client_guid=c.guid, seq=c.seq, steps=op[1]))
            pending = c
            out.append({"sent": op[1]})
        elif kind == "wait_step":
            c = pending
            reply = None
            while reply is None and time.monotonic() < deadline:
                for s in c.reader.take(N=10):
                    if s.client_guid == c.guid and s.seq == c.seq:
                        reply = s
                time.sleep(0.005)
            if reply is None:
                rp.fail("no reply to the step request")
            out.append({"result": reply.result.result, "message": reply.result.error_message})
        elif kind == "set_state":
            r = client("set_simulation_state").call(state=rp.SimulationState(state=op[1]))
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "get_state":
            r = client("get_simulation_state").call(structure_needs_at_least_one_member=0)
            out.append({"state": r.state.state, "result": r.result.result})
        elif kind == "reset":
            r = client("reset_simulation").call(scope=op[1])
            out.append({"result": r.result.result, "message": r.result.error_message})
        elif kind == "set":
            p = rp.Parameter(name=op[1], value=rp.value_to_wire(op[2]))
            r = client("set_parameters").call(parameters=[p])
            out.append({"successful": r.results[0].successful, "reason": r.results[0].reason})
        else:
            rp.fail(f"unknown op {kind}")
        out[-1] = {"op": kind, "seconds": time.monotonic() - t0, "reply": out[-1]}
    print(json.dumps(out))


def cmd_rosout(args):
    """`subscribers` late transient-local readers of /rosout, one after another (each created
    after the previous one got its messages): how many messages each received."""
    qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1000),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    deadline = time.monotonic() + args.timeout
    counts = []
    for _ in range(args.subscribers):
        dp = DomainParticipant(domain())
        reader = DataReader(dp, Topic(dp, "rt/rosout", Log, qos=qos), qos=qos)
        got = []
        quiet_since = time.monotonic()
        # Until `min` messages arrived and nothing new for 1 s, or the deadline.
        while time.monotonic() < deadline:
            new = reader.take(N=1000)
            if new:
                got.extend(m.msg for m in new)
                quiet_since = time.monotonic()
            elif len(got) >= args.min and time.monotonic() - quiet_since > 1.0:
                break
            time.sleep(0.01)
        counts.append({"count": len(got), "first": got[:1], "last": got[-1:]})
        del reader, dp
    print(json.dumps(counts))


def cmd_soak(args):
    """One soak client: random valid calls for `seconds` (parameter sets, pause/play, steps,
    resets, scene loads, gets), every reply required; or, with --malformed, garbage requests
    at a steady rate between valid gets. Prints the counts."""
    import random
    import struct

    rnd = random.Random(args.seed)
    end = time.monotonic() + args.seconds
    # Each call has its own deadline: a reply later than 30 s counts as missing.
    dp = DomainParticipant(domain())
    clients = {}

    def client(kind):
        if kind not in clients:
            clients[kind] = rp.Client(dp, f"{args.node}/{kind}", kind, time.monotonic() + 60)
        c = clients[kind]
        c.deadline = time.monotonic() + 30
        return c

    counts = {"calls": 0, "malformed_sent": 0}
    scenes = args.scenes or []
    raw_writers = []
    if args.malformed:
        for i, kind in enumerate(("get_parameters", "set_parameters", "step_simulation", "load_scene")):
            req_t, _ = rp.SERVICES[kind]
            raw_t = rp.idl_struct(f"SoakRaw{i}", req_t.__idl_typename__, {"raw": rp.sequence[uint8]})
            w = rp.DataWriter(dp, Topic(dp, f"rq/{rp.dds_name(args.node)}/{kind}Request", raw_t, qos=rp.RELIABLE), qos=rp.RELIABLE)
            raw_writers.append((w, raw_t))
    while time.monotonic() < end:
        if args.malformed:
            for w, raw_t in raw_writers:
                junk = os.urandom(rnd.randrange(0, 64)) + struct.pack("<I", 0x7FFFFFFF)
                w.write(raw_t(raw=list(junk)))
                counts["malformed_sent"] += 1
            client("get_parameters").call(names=["kappa"])
            counts["calls"] += 1
            time.sleep(0.01)
            continue
        op = rnd.choice(["set", "set", "get", "pause", "play", "step", "reset", "load", "state"])
        if op == "set":
            name, value = rnd.choice([
                ("kappa", rnd.uniform(0.0, 0.02)),
                ("real_time_factor", rnd.uniform(0.5, 1.0)),
                ("kappa", -1.0),  # rejected: still a valid call
            ])
            client("set_parameters").call(parameters=[rp.Parameter(name=name, value=rp.value_to_wire(value))])
        elif op == "get":
            client("get_parameters").call(names=["kappa", "rate_hz", "scene"])
        elif op == "pause":
            client("set_simulation_state").call(state=rp.SimulationState(state=2))
        elif op == "play":
            client("set_simulation_state").call(state=rp.SimulationState(state=1))
        elif op == "step":
            client("step_simulation").call(steps=rnd.randrange(1, 5))
        elif op == "reset":
            client("reset_simulation").call(scope=255)
        elif op == "load" and scenes:
            client("load_scene").call(scene=rnd.choice(scenes))
        else:
            client("get_simulation_state").call(structure_needs_at_least_one_member=0)
        counts["calls"] += 1
        time.sleep(rnd.uniform(0.0, 0.2))
    print(json.dumps(counts))


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("calls")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--ops", required=True)
    p.add_argument("--timeout", type=float, default=30)
    p = sub.add_parser("rosout")
    p.add_argument("--subscribers", type=int, default=5)
    p.add_argument("--min", type=int, default=1)
    p.add_argument("--timeout", type=float, default=60)
    p = sub.add_parser("soak")
    p.add_argument("--node", default="/otm_sim")
    p.add_argument("--seconds", type=float, default=60)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--malformed", action="store_true")
    p.add_argument("--scenes", nargs="*")
    args = ap.parse_args()
    {"calls": cmd_calls, "rosout": cmd_rosout, "soak": cmd_soak}[args.cmd](args)


if __name__ == "__main__":
    main()
