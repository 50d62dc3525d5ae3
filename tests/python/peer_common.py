"""What the parameter peers (tests/python/ros_peer.py on Cyclone DDS, rclpy_peer.py on rclpy)
print alike. Plain Python: rclpy_peer.py runs in the ROS 2 environment, without cyclonedds.
"""


def descriptor_json(d):
    """An rcl_interfaces/msg/ParameterDescriptor as JSON (the ranges as [from, to, step] lists)."""
    return {
        "name": d.name,
        "type": d.type,
        "description": d.description,
        "additional_constraints": d.additional_constraints,
        "read_only": d.read_only,
        "floating_point_range": [[x.from_value, x.to_value, x.step] for x in d.floating_point_range],
        "integer_range": [[x.from_value, x.to_value, x.step] for x in d.integer_range],
    }
