"""Shared by the stand-in ROS 2 peers of tests/tests/ros2_interop.rs.

A peer written only from rmw_zenoh's documented wire format, with the
eclipse-zenoh package and rosbags' CDR (de)serializer: key expressions
`<domain>/<topic>/<dds type>/<RIHS01 hash>`, the 33-byte attachment
(i64 LE sequence number, i64 LE source timestamp, 0x10, 16-byte GID) and
`@ros2_lv/...` liveliness tokens. Scouting is off; only 127.0.0.1.
"""

import json
import time

import zenoh
import zenoh.ext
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
    """rmw_zenoh's attachment, written by zenoh-ext's serializer as rmw_zenoh
    writes it: (int64 sequence number, int64 source timestamp, the GID as a
    byte sequence)."""
    return zenoh.ext.z_serialize((zenoh.ext.Int64(seq), zenoh.ext.Int64(time.time_ns()), bytes(gid)))


def parse_attachment(sample):
    """(sequence number, source timestamp, GID) of a sample's attachment, read
    with zenoh-ext's deserializer; raises when it is not rmw_zenoh's."""
    if sample.attachment is None:
        raise ValueError("a sample without rmw_zenoh's attachment")
    seq, stamp, gid = zenoh.ext.z_deserialize(
        tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], sample.attachment)
    return int(seq), int(stamp), bytes(gid)


def wait_for_token(sess, pattern, timeout_s):
    """Polls liveliness until a token matching `pattern` exists; returns its key."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        for reply in sess.liveliness().get(pattern, timeout=1.0):
            if reply.ok is not None:
                return str(reply.ok.key_expr)
        time.sleep(0.2)
    raise SystemExit(f"no liveliness token matching {pattern} within {timeout_s} s")


def graph(sess, domain=0):
    """The ROS 2 graph as `ros2 topic list` / `ros2 node list` build it over
    rmw_zenoh: every liveliness token under `@ros2_lv/<domain>/`, split as
    rmw_zenoh's `Entity::make` splits it (design.md, "Graph Cache")."""
    out = []
    for reply in sess.liveliness().get(f"@ros2_lv/{domain}/**", timeout=2.0):
        if reply.ok is None:
            continue
        parts = str(reply.ok.key_expr).split("/")
        entity = {"kind": parts[5], "node": parts[8].replace("%", "/"), "key": str(reply.ok.key_expr)}
        if parts[5] != "NN":
            if len(parts) != 13:
                raise ValueError(f"{reply.ok.key_expr}: an entity token has 13 chunks, not {len(parts)}")
            qos = parts[12].split(":")
            if len(qos) != 6:
                raise ValueError(f"{reply.ok.key_expr}: the QoS chunk has 6 fields, not {len(qos)}")
            entity.update(topic=parts[9].replace("%", "/"), type=parts[10], hash=parts[11],
                          durability=qos[1] or "2", depth=qos[2].split(",")[1] or "42")
        out.append(entity)
    return out
