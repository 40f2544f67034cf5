"""Bags recorded elsewhere, written and read by tools nobody here wrote
(tests/tests/foreign_bags.rs runs this with the test venv's Python).

  bags.py write --frames DIR --out BAG.mcap --manifest M.json
          [--compression zstd|lz4|none] [--encoding mono8|rgb8|bgr8|yuv422|bayer_rggb8]
          [--poses topics|tf] [--odom-type nav_msgs/msg/Odometry]
      A robot bag as rosbag2 would record it: the grayscale frames
      DIR/leftNN.pgm on /camera/color/image_raw (in --encoding) and
      DIR/rightNN.pgm on /camera/infra1/image_raw (mono8), frame i stamped
      i x 100 ms, a CameraInfo beside each (ignored by rigcal), and base
      poses on /odom (Odometry) and /amcl_pose (PoseWithCovarianceStamped)
      or on /tf (map -> odom -> base_link). Message definitions from
      rosbags' Jazzy typestore, CDR and chunks (zstd or lz4) by
      mcap-ros2-support / mcap, MCAP sequence left at 0 (as rosbag2 does).
      M.json records every value written.

  bags.py check-stereo --recording stereo.mcap --images DIR
      The official mcap reader with mcap-ros2-support's decoder reads the
      bundled recording: each /rigcal/<camera>/image_raw/compressed
      message is the camera's NN-th JPEG byte for byte, stamp NN x 100 ms.

  bags.py check-converted --recording REC.mcap --manifest M.json
      The same reader decodes what `rigcal convert` made of the bag: frames
      on /rigcal/left/image_raw and /rigcal/right/image_raw with the bag's
      size, encoding (UYVY as YUYV), pixels (by SHA-256) and stamps, and
      the poses on /rigcal/odom with the values the bag held (from /tf:
      odom -> base_link, and map -> odom composed with it).

  bags.py dump --recording REC.mcap
      The same reader decodes every message of a rigcal recording (its
      rigcal_msgs/msg/* types included, from the schema texts the recording
      carries) and prints one JSON line per message: topic, schema,
      sequence, log time and the message's fields (uint8[] fields as
      {"len", "crc32", "text": the UTF-8 text or null}).

Prints one line per check; exits 1 naming the first mismatch.
"""

import argparse
import hashlib
import json
import math
import sys
import zlib
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer
from rosbags.typesys import Stores, get_typestore

STEP_NS = 100_000_000
COLOR = "/camera/color/image_raw"
INFRA = "/camera/infra1/image_raw"


def fail(msg):
    print(f"bags.py: {msg}", file=sys.stderr)
    sys.exit(1)


def read_pgm(path):
    data = path.read_bytes()
    parts = data.split(maxsplit=4)
    if parts[0] != b"P5" or int(parts[3]) != 255:
        fail(f"{path}: not an 8-bit binary PGM")
    w, h = int(parts[1]), int(parts[2])
    return w, h, np.frombuffer(parts[4][: w * h], dtype=np.uint8).reshape(h, w)


def encode(gray, encoding):
    """The bag's pixels of a gray frame: (step, bytes)."""
    h, w = gray.shape
    if encoding in ("mono8", "bayer_rggb8"):
        return w, gray.tobytes()
    if encoding in ("rgb8", "bgr8"):
        return 3 * w, np.repeat(gray[:, :, None], 3, axis=2).tobytes()
    if encoding == "yuv422":  # UYVY: U Y0 V Y1, neutral chroma
        out = np.full((h, 2 * w), 128, dtype=np.uint8)
        out[:, 1::2] = gray
        return 2 * w, out.tobytes()
    fail(f"unknown --encoding {encoding}")


def stamp(ns):
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def sha(b):
    return hashlib.sha256(bytes(b)).hexdigest()


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def rotate(q, v):
    x, y, z, w = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return list(r @ np.array(v))


def yaw_quat(yaw):
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def write(args):
    ts = get_typestore(Stores.ROS2_JAZZY)
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
        args.compression
    ]
    frames = Path(args.frames)
    lefts = sorted(frames.glob("left*.pgm"))
    rights = sorted(frames.glob("right*.pgm"))
    if not lefts or len(lefts) != len(rights):
        fail(f"{frames}: expected as many left*.pgm as right*.pgm")
    manifest = {"frames": {COLOR: [], INFRA: []}, "odom": [], "map": [], "encoding": args.encoding}
    with open(args.out, "wb") as f:
        w = Writer(f, compression=comp)
        schemas = {}
        for t in [
            "sensor_msgs/msg/Image",
            "sensor_msgs/msg/CameraInfo",
            args.odom_type,
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            "tf2_msgs/msg/TFMessage",
        ]:
            text, _ = ts.generate_msgdef(t, ros_version=2)
            schemas[t] = w.register_msgdef(t, text)

        def put(topic, type_, msg, t):
            # sequence stays 0: rosbag2 records none.
            w.write_message(topic, schemas[type_], msg, log_time=t, publish_time=t)

        for i, (lp, rp) in enumerate(zip(lefts, rights)):
            t = i * STEP_NS
            # The base: a drive along x with a turn; localization offset from odometry.
            odom_xyz = [0.5 * i, 0.1 * i * i, 0.0]
            odom_q = yaw_quat(0.05 * i)
            map_from_odom = ([2.0, -1.0, 0.0], yaw_quat(0.3))
            if args.poses == "topics":
                cov = [0.01 * (k + 1) if k % 7 == 0 else 0.0 for k in range(36)]
                odom = {
                    "header": {"stamp": stamp(t), "frame_id": "odom"},
                    "child_frame_id": "base_link",
                    "pose": {
                        "pose": {
                            "position": dict(zip("xyz", odom_xyz)),
                            "orientation": dict(zip("xyzw", odom_q)),
                        },
                        "covariance": cov,
                    },
                    "twist": {
                        "twist": {"linear": {"x": 0.5, "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": 0.1}},
                        "covariance": [0.0] * 36,
                    },
                }
                put("/odom", args.odom_type, odom, t)
                amcl_xyz = [odom_xyz[0] + 2.0, odom_xyz[1] - 1.0, 0.0]
                amcl_q = yaw_quat(0.05 * i + 0.3)
                amcl_cov = [0.002 * (k + 1) if k % 7 == 0 else 0.0 for k in range(36)]
                put(
                    "/amcl_pose",
                    "geometry_msgs/msg/PoseWithCovarianceStamped",
                    {
                        "header": {"stamp": stamp(t), "frame_id": "map"},
                        "pose": {
                            "pose": {
                                "position": dict(zip("xyz", amcl_xyz)),
                                "orientation": dict(zip("xyzw", amcl_q)),
                            },
                            "covariance": amcl_cov,
                        },
                    },
                    t,
                )
                manifest["odom"].append({"stamp_ns": t, "position": odom_xyz, "orientation": odom_q, "covariance": cov})
                manifest["map"].append({"stamp_ns": t, "position": amcl_xyz, "orientation": amcl_q, "covariance": amcl_cov})
            else:
                def tf(parent, child, xyz, q):
                    return {
                        "header": {"stamp": stamp(t), "frame_id": parent},
                        "child_frame_id": child,
                        "transform": {"translation": dict(zip("xyz", xyz)), "rotation": dict(zip("xyzw", q))},
                    }

                put(
                    "/tf",
                    "tf2_msgs/msg/TFMessage",
                    {
                        "transforms": [
                            tf("map", "odom", *map_from_odom),
                            tf("odom", "base_link", odom_xyz, odom_q),
                            tf("base_link", "camera_link", [0.2, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0]),
                        ]
                    },
                    t,
                )
                m_xyz = [a + b for a, b in zip(map_from_odom[0], rotate(map_from_odom[1], odom_xyz))]
                m_q = quat_mul(map_from_odom[1], odom_q)
                zero = [0.0] * 36
                manifest["odom"].append({"stamp_ns": t, "position": odom_xyz, "orientation": odom_q, "covariance": zero})
                manifest["map"].append({"stamp_ns": t, "position": m_xyz, "orientation": m_q, "covariance": zero})
            for topic, path, enc in [(COLOR, lp, args.encoding), (INFRA, rp, "mono8")]:
                width, height, gray = read_pgm(path)
                step, data = encode(gray, enc)
                put(
                    topic,
                    "sensor_msgs/msg/Image",
                    {
                        "header": {"stamp": stamp(t), "frame_id": "camera_color_optical_frame"},
                        "height": height,
                        "width": width,
                        "encoding": enc,
                        "is_bigendian": 0,
                        "step": step,
                        "data": data,
                    },
                    t,
                )
                put(
                    topic.rsplit("/", 1)[0] + "/camera_info",
                    "sensor_msgs/msg/CameraInfo",
                    {
                        "header": {"stamp": stamp(t), "frame_id": "camera_color_optical_frame"},
                        "height": height,
                        "width": width,
                        "distortion_model": "plumb_bob",
                        "d": [0.0] * 5,
                        "k": [500.0, 0, 320, 0, 500.0, 240, 0, 0, 1],
                        "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                        "p": [500.0, 0, 320, 0, 0, 500.0, 240, 0, 0, 0, 1, 0],
                        "binning_x": 0,
                        "binning_y": 0,
                        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
                    },
                    t,
                )
                manifest["frames"][topic].append(
                    {"stamp_ns": t, "width": width, "height": height, "encoding": enc, "step": step, "sha256": sha(data),
                     "gray_sha256": sha(gray.tobytes())}
                )
        w.finish()
    Path(args.manifest).write_text(json.dumps(manifest, indent=1))
    print(f"write: {args.out}: {len(lefts)} frames per camera, {args.encoding}, {args.compression} chunks, poses from {args.poses}")


def decoded(path):
    """(topic, schema name, message, decoded) in file order, by the official reader."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            yield channel.topic, schema.name, message, msg


def ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def check_stereo(args):
    images = Path(args.images)
    seen = {}
    for topic, schema, message, msg in decoded(args.recording):
        if not topic.endswith("/image_raw/compressed"):
            continue
        camera = topic.split("/")[2]
        i = seen.get(camera, 0)
        seen[camera] = i + 1
        files = sorted(images.glob(f"{camera}*.jpg"))
        if schema != "sensor_msgs/msg/CompressedImage" or msg.format != "jpeg":
            fail(f"{topic} #{i}: {schema} format {msg.format!r}")
        if bytes(msg.data) != files[i].read_bytes():
            fail(f"{topic} #{i}: data differs from {files[i]}")
        if ns(msg.header) != i * STEP_NS or message.log_time != i * STEP_NS or message.sequence != i:
            fail(f"{topic} #{i}: stamp {ns(msg.header)} log {message.log_time} sequence {message.sequence}")
    if seen != {"left": 13, "right": 13}:
        fail(f"frames per camera: {seen}")
    print(f"check-stereo: {args.recording}: {seen} JPEGs byte for byte, stamps and sequence numbers as written")


def close(a, b, what):
    for x, y in zip(a, b):
        if abs(x - y) > 1e-12 * max(1.0, abs(y)):
            fail(f"{what}: {list(a)} != {list(b)}")


def check_converted(args):
    manifest = json.loads(Path(args.manifest).read_text())
    cams = {"/rigcal/left/image_raw": COLOR, "/rigcal/right/image_raw": INFRA}
    seen = {t: 0 for t in cams}
    poses = {"odom": 0, "map": 0}
    for topic, schema, message, msg in decoded(args.recording):
        if topic in cams:
            i = seen[topic]
            seen[topic] += 1
            want = manifest["frames"][cams[topic]][i]
            enc = {"yuv422": "yuv422_yuy2"}.get(want["encoding"], want["encoding"])
            got = (msg.width, msg.height, msg.encoding, ns(msg.header), message.sequence)
            if got != (want["width"], want["height"], enc, want["stamp_ns"], i):
                fail(f"{topic} #{i}: (width, height, encoding, stamp, sequence) {got}, wrote {want}")
            data = bytes(msg.data)
            if want["encoding"] == "yuv422":
                # UYVY -> YUYV: each byte pair swapped.
                a = np.frombuffer(data, dtype=np.uint8).reshape(-1, 2)[:, ::-1]
                data = a.tobytes()
            if sha(data) != want["sha256"]:
                fail(f"{topic} #{i}: pixels differ from the bag's")
        elif topic == "/rigcal/odom":
            frame = msg.header.frame_id
            i = poses[frame]
            poses[frame] += 1
            want = manifest[frame][i]
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            if ns(msg.header) != want["stamp_ns"] or message.sequence != i or msg.child_frame_id != "base_link":
                fail(f"{topic} {frame} #{i}: stamp {ns(msg.header)} sequence {message.sequence}, wrote {want['stamp_ns']}")
            close([p.x, p.y, p.z], want["position"], f"{frame} #{i} position")
            close([q.x, q.y, q.z, q.w], want["orientation"], f"{frame} #{i} orientation")
            close(list(msg.pose.covariance), want["covariance"], f"{frame} #{i} covariance")
    n = len(manifest["frames"][COLOR])
    if set(seen.values()) != {n} or poses != {"odom": n, "map": n}:
        fail(f"counts: frames {seen}, poses {poses}, wrote {n} of each")
    print(f"check-converted: {args.recording}: {n} frames per camera ({manifest['encoding']}), {n} odom and {n} map poses as the bag held them")


def plain(v):
    """A decoded message as JSON values."""
    if isinstance(v, (bytes, bytearray, memoryview)):
        b = bytes(v)
        try:
            text = b.decode("utf-8")
        except UnicodeDecodeError:
            text = None
        return {"len": len(b), "crc32": zlib.crc32(b), "text": text}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    return v


def dump(args):
    n = 0
    for topic, schema, message, msg in decoded(args.recording):
        line = {"topic": topic, "schema": schema, "sequence": message.sequence, "log_time": message.log_time,
                "msg": plain(msg)}
        print(json.dumps(line))
        n += 1
    if n == 0:
        fail(f"{args.recording}: no messages")


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write")
    w.add_argument("--frames", required=True)
    w.add_argument("--out", required=True)
    w.add_argument("--manifest", required=True)
    w.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    w.add_argument("--encoding", default="mono8")
    w.add_argument("--poses", default="topics", choices=["topics", "tf"])
    w.add_argument("--odom-type", default="nav_msgs/msg/Odometry")
    s = sub.add_parser("check-stereo")
    s.add_argument("--recording", required=True)
    s.add_argument("--images", required=True)
    c = sub.add_parser("check-converted")
    c.add_argument("--recording", required=True)
    c.add_argument("--manifest", required=True)
    d = sub.add_parser("dump")
    d.add_argument("--recording", required=True)
    args = ap.parse_args()
    {"write": write, "check-stereo": check_stereo, "check-converted": check_converted, "dump": dump}[args.cmd](args)


if __name__ == "__main__":
    main()
