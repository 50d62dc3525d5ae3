"""Shared helpers of the bag readers: turn decoded messages into plain JSON values."""

import json
import sys

import numpy as np

FLOAT32 = 7


def cloud_columns(msg):
    """The FLOAT32 columns of a PointCloud2 as {name: [values]} (little-endian, height 1)."""
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    n = msg.width * msg.height
    rows = data[: n * msg.point_step].reshape(n, msg.point_step)
    cols = {}
    for f in msg.fields:
        if f.datatype != FLOAT32 or f.count != 1:
            raise ValueError(f'field {f.name}: datatype {f.datatype} count {f.count}')
        column = rows[:, f.offset : f.offset + 4].copy().view('<f4').reshape(n)
        cols[f.name] = column.astype(np.float64).tolist()
    return cols


def summarize(type_name, msg):
    """The fields the tests compare, per type."""
    if type_name == 'sensor_msgs/msg/PointCloud2':
        return {
            'stamp': [msg.header.stamp.sec, msg.header.stamp.nanosec],
            'frame_id': msg.header.frame_id,
            'height': msg.height,
            'width': msg.width,
            'point_step': msg.point_step,
            'row_step': msg.row_step,
            'is_bigendian': bool(msg.is_bigendian),
            'is_dense': bool(msg.is_dense),
            'columns': cloud_columns(msg),
        }
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        return {
            'status': [
                {
                    'level': int(s.level) if not isinstance(s.level, bytes) else s.level[0],
                    'name': s.name,
                    'message': s.message,
                    'hardware_id': s.hardware_id,
                    'values': [[kv.key, kv.value] for kv in s.values],
                }
                for s in msg.status
            ]
        }
    if type_name == 'rosgraph_msgs/msg/Clock':
        return {'clock': [msg.clock.sec, msg.clock.nanosec]}
    if type_name == 'rcl_interfaces/msg/ParameterEvent':
        return {
            'node': msg.node,
            'changed': [
                [p.name, int(p.value.type), float(p.value.double_value)]
                for p in msg.changed_parameters
            ],
            'new': [[p.name, int(p.value.type)] for p in msg.new_parameters],
        }
    if type_name == 'rcl_interfaces/msg/Log':
        return {'level': int(msg.level), 'name': msg.name, 'msg': msg.msg, 'line': int(msg.line)}
    if type_name == 'otm_msgs/msg/SolverStatus':
        return {
            'sim_time': float(msg.sim_time),
            'step': int(msg.step),
            'kappa': float(msg.kappa),
            'substeps': int(msg.substeps),
            'under_resolved': bool(msg.under_resolved),
            'dt_limited_by': msg.dt_limited_by,
            'late_ticks': int(msg.late_ticks),
            'accuracy': msg.accuracy,
        }
    return {}


def args():
    """The command-line arguments after an optional leading `--out FILE`."""
    argv = sys.argv[1:]
    return argv[2:] if argv[:1] == ['--out'] else argv


def emit(value):
    """Writes the JSON result to the `--out` file if given (large outputs through a pipe that
    nobody drains would block), else to stdout."""
    argv = sys.argv[1:]
    if argv[:1] == ['--out']:
        with open(argv[1], 'w') as f:
            json.dump(value, f)
    else:
        json.dump(value, sys.stdout)
