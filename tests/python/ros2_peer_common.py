"""Shared by the stand-in ROS 2 peers of tests/tests/ros2_interop.rs.

A peer written only from rmw_zenoh's documented wire format, with the
eclipse-zenoh package and rosbags' CDR (de)serializer: key expressions
`<domain>/<topic>/<dds type>/<RIHS01 hash>`, the 33-byte attachment
(i64 LE sequence number, i64 LE source timestamp, 0x10, 16-byte GID) and
`@ros2_lv/...` liveliness tokens. Scouting is off; only 127.0.0.1.
"""

import json
import struct
import time

import zenoh
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def session(listen=None, connect=None):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return zenoh.open(conf)


def dds_name(ros_type):
    pkg, _msg, name = ros_type.split("/")
    return f"{pkg}::msg::dds_::{name}_"


def key(domain, topic, ros_type, hash_=None):
    return f"{domain}/{topic.strip('/')}/{dds_name(ros_type)}/{hash_ or TYPESTORE.hash_rihs01(ros_type)}"


def attachment(seq, gid=b"\x42" * 16):
    return struct.pack("<qq", seq, time.time_ns()) + b"\x10" + gid


def wait_for_token(sess, pattern, timeout_s):
    """Polls liveliness until a token matching `pattern` exists; returns its key."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        for reply in sess.liveliness().get(pattern, timeout=1.0):
            if reply.ok is not None:
                return str(reply.ok.key_expr)
        time.sleep(0.2)
    raise SystemExit(f"no liveliness token matching {pattern} within {timeout_s} s")
