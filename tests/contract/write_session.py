#!/usr/bin/env python3
"""Writes a small synthetic robot calibration session folder from
docs/recording.md alone (no rigcal code): DIR/session.mcap and
DIR/pipeline.toml.

    python3 tests/contract/write_session.py --out DIR [--seed N]

The session: one camera `rgb` of a simulated RGB-D unit on a robot base,
5 waypoints in front of a lift rig, an in-place turn either way at each,
2 lift heights per station. Nothing is rendered: the recording carries the
corners (true projections plus noise) on /rigcal/rgb/corners and the
registered depth of the board plane on /rigcal/depth/image_raw, with ROS
drivers' frame_ids (camera_color_optical_frame, camera_depth_optical_frame),
localization and wheel odometry on /rigcal/odom, lift states and the
sequencer's commands. The metadata record comes after the messages, and
the file has no summary section (both allowed by the doc).

Python 3 standard library only.
"""

import argparse
import math
import random
import struct
from pathlib import Path

# ---------------------------------------------------------------- geometry

def rot_rpy(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), radians, as 3x3 rows."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def matvec(a, v):
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


class Pose3:
    """a_from_b: x_a = R x_b + t."""

    def __init__(self, r, t):
        self.r, self.t = r, list(t)

    @staticmethod
    def of(xyz, rpy_deg):
        return Pose3(rot_rpy(*[math.radians(a) for a in rpy_deg]), xyz)

    @staticmethod
    def planar(x, y, yaw):
        return Pose3(rot_rpy(0.0, 0.0, yaw), [x, y, 0.0])

    def __mul__(self, o):
        return Pose3(matmul(self.r, o.r), [a + b for a, b in zip(matvec(self.r, o.t), self.t)])

    def apply(self, p):
        return [a + b for a, b in zip(matvec(self.r, p), self.t)]

    def inverse(self):
        rt = transpose(self.r)
        return Pose3(rt, [-v for v in matvec(rt, self.t)])


# The scene, in the terms of the [scene] table (docs: README).
BOARD_COLS, BOARD_ROWS, SQUARE_M = 9, 6, 0.03
MAP_FROM_RIG = ([2.0, 0.0, 0.0], [0.0, 0.0, 0.0])
LIFT_AXIS = [0.0, 0.0, 1.0]
RIG_FROM_BOARD_AT_ZERO = ([0.0, 0.12, 0.8], [-90.0, 0.0, -90.0])
HEIGHT_RANGE_M = [0.0, 0.3]
NOMINAL_MOUNT_RPY = [-90.0, 0.0, -90.0]
# The true camera mount (base_from_camera), about a degree off nominal.
TRUE_MOUNT = ([0.156, 0.042, 0.798], [-91.0, 0.5, -88.8])
# The camera: pinhole, OpenCV pixel convention, a little barrel distortion.
WIDTH, HEIGHT = 640, 480
FX, FY, CX, CY = 610.0, 608.0, 321.5, 238.0
K1, K2 = -0.08, 0.02
WAYPOINTS = [(0.90, 0.00, 0.0), (0.80, 0.22, -12.0), (0.80, -0.22, 12.0), (1.05, 0.10, 6.0), (0.70, -0.08, -4.0)]
TURNS_DEG = [0.0, -8.0, 8.0]
LIFT_HEIGHTS_M = [0.05, 0.22]
CORNER_NOISE_PX = 0.15
LOC_NOISE = (0.008, math.radians(0.4))
ODOM_NOISE = (0.0008, math.radians(0.04))


def project(camera_from_point):
    """Pixel of a point in the camera's optical frame (x right, y down, z forward)."""
    x, y, z = camera_from_point
    if z <= 0.05:
        return None
    a, b = x / z, y / z
    r2 = a * a + b * b
    d = 1.0 + K1 * r2 + K2 * r2 * r2
    return FX * a * d + CX, FY * b * d + CY


# ------------------------------------------------------------------- CDR

class Cdr:
    """CDR_LE: the 4-byte encapsulation header, then fields aligned to
    their size counted from the end of the header."""

    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")

    def _align(self, n):
        pad = (n - (len(self.b) - 4) % n) % n
        self.b += b"\x00" * pad

    def u8(self, v):
        self.b += struct.pack("<B", v)

    def boolean(self, v):
        self.u8(1 if v else 0)

    def u32(self, v):
        self._align(4)
        self.b += struct.pack("<I", v)

    def i32(self, v):
        self._align(4)
        self.b += struct.pack("<i", v)

    def u64(self, v):
        self._align(8)
        self.b += struct.pack("<Q", v)

    def f32(self, v):
        self._align(4)
        self.b += struct.pack("<f", v)

    def f64(self, v):
        self._align(8)
        self.b += struct.pack("<d", v)

    def string(self, s):
        data = s.encode()
        self.u32(len(data) + 1)
        self.b += data + b"\x00"

    def raw_bytes(self, data):
        self.u32(len(data))
        self.b += data

    def header(self, stamp_ns, frame_id):
        self.i32(stamp_ns // 1_000_000_000)
        self.u32(stamp_ns % 1_000_000_000)
        self.string(frame_id)


# ------------------------------------------------------------------ MCAP

def mstr(s):
    data = s.encode()
    return struct.pack("<I", len(data)) + data


def record(opcode, body):
    return struct.pack("<BQ", opcode, len(body)) + body


MAGIC = b"\x89MCAP0\r\n"
HEADER_STD = "std_msgs/Header header\n"
DEPS = (
    "=" * 80 + "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + "=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
SCHEMAS = {
    "rigcal_msgs/msg/Corners": HEADER_STD
    + "uint64 frame_seq\nuint32 image_width\nuint32 image_height\nuint32 board_cols\nuint32 board_rows\n"
    "bool found\nbool partial\nuint32 count\nfloat32 sharpness\nrigcal_msgs/Corner[] corners\n"
    + "=" * 80 + "\nMSG: rigcal_msgs/Corner\nfloat64 x\nfloat64 y\nfloat32 quality\nbool valid\n" + DEPS,
    "sensor_msgs/msg/Image": HEADER_STD
    + "uint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n" + DEPS,
    "nav_msgs/msg/Odometry": HEADER_STD
    + "string child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n" + DEPS,
    "rigcal_msgs/msg/LiftState": HEADER_STD + "uint64 seq\nfloat64 height_mm\nuint8 motion\nstring last_error\n" + DEPS,
    "rigcal_msgs/msg/Command": HEADER_STD
    + "uint64 seq\nuint8 kind\nfloat64 lift_height_mm\nuint32 waypoint\nfloat64 x\nfloat64 y\nfloat64 yaw\n" + DEPS,
}
TOPICS = {
    "/rigcal/rgb/corners": "rigcal_msgs/msg/Corners",
    "/rigcal/depth/image_raw": "sensor_msgs/msg/Image",
    "/rigcal/odom": "nav_msgs/msg/Odometry",
    "/rigcal/lift/state": "rigcal_msgs/msg/LiftState",
    "/rigcal/commands": "rigcal_msgs/msg/Command",
}


class McapWriter:
    """Magic, Header, Schemas and Channels, Messages, (Metadata), DataEnd,
    Footer without a summary, magic."""

    def __init__(self, path):
        self.f = open(path, "wb")
        self.f.write(MAGIC)
        self.f.write(record(0x01, mstr("ros2") + mstr("write_session.py")))
        self.channels = {}
        schema_ids = {}
        for i, (name, text) in enumerate(SCHEMAS.items(), start=1):
            data = text.encode()
            self.f.write(record(0x03, struct.pack("<H", i) + mstr(name) + mstr("ros2msg") + struct.pack("<I", len(data)) + data))
            schema_ids[name] = i
        for i, (topic, schema) in enumerate(TOPICS.items(), start=1):
            self.f.write(record(0x04, struct.pack("<HH", i, schema_ids[schema]) + mstr(topic) + mstr("cdr") + struct.pack("<I", 0)))
            self.channels[topic] = i

    def message(self, topic, sequence, stamp_ns, cdr):
        head = struct.pack("<HIQQ", self.channels[topic], sequence, stamp_ns, stamp_ns)
        self.f.write(record(0x05, head + bytes(cdr.b)))

    def metadata(self, name, entries):
        body = b"".join(mstr(k) + mstr(v) for k, v in entries.items())
        self.f.write(record(0x0C, mstr(name) + struct.pack("<I", len(body)) + body))

    def close(self):
        self.f.write(record(0x0F, struct.pack("<I", 0)))
        self.f.write(record(0x02, struct.pack("<QQI", 0, 0, 0)))
        self.f.write(MAGIC)
        self.f.close()


# -------------------------------------------------------------- messages

def corners_msg(stamp_ns, frame_seq, points):
    c = Cdr()
    c.header(stamp_ns, "camera_color_optical_frame")
    c.u64(frame_seq)
    c.u32(WIDTH)
    c.u32(HEIGHT)
    c.u32(BOARD_COLS)
    c.u32(BOARD_ROWS)
    valid = [p is not None for p in points]
    c.boolean(all(valid))
    c.boolean(any(valid) and not all(valid))
    c.u32(sum(valid))
    c.f32(0.0)
    c.u32(len(points))
    for p in points:
        x, y = p if p is not None else (0.0, 0.0)
        c.f64(x)
        c.f64(y)
        c.f32(1.0 if p is not None else 0.0)
        c.boolean(p is not None)
    return c


def depth_msg(stamp_ns, camera_from_board):
    """The board plane's depth (mm of camera z) at every pixel, registered
    to the camera (ignoring its distortion, as a depth unit registering to
    the undistorted model would; the solve samples it at the corners)."""
    n = camera_from_board.r[0][2], camera_from_board.r[1][2], camera_from_board.r[2][2]
    c0 = sum(a * b for a, b in zip(n, camera_from_board.t))
    rows = []
    for v in range(HEIGHT):
        by = n[1] * (v - CY) / FY + n[2]
        ax = n[0] / FX
        row = []
        for u in range(WIDTH):
            den = ax * (u - CX) + by
            z = c0 / den if abs(den) > 1e-9 else 0.0
            row.append(int(round(z * 1000.0)) if 0.0 < z < 60.0 else 0)
        rows.append(struct.pack("<%dH" % WIDTH, *row))
    c = Cdr()
    c.header(stamp_ns, "camera_depth_optical_frame")
    c.u32(HEIGHT)
    c.u32(WIDTH)
    c.string("16UC1")
    c.u8(0)
    c.u32(2 * WIDTH)
    c.raw_bytes(b"".join(rows))
    return c


def pose_msg(stamp_ns, frame, x, y, yaw, sigma_xy, sigma_yaw):
    c = Cdr()
    c.header(stamp_ns, frame)
    c.string("base_link")
    for v in (x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)):
        c.f64(v)
    cov = [0.0] * 36
    cov[0] = cov[7] = sigma_xy ** 2
    cov[35] = sigma_yaw ** 2
    for v in cov:
        c.f64(v)
    for _ in range(6 + 36):
        c.f64(0.0)
    return c


def lift_msg(stamp_ns, seq, height_mm, motion):
    c = Cdr()
    c.header(stamp_ns, "lift")
    c.u64(seq)
    c.f64(height_mm)
    c.u8(motion)
    c.string("")
    return c


def command_msg(stamp_ns, seq, kind, lift_height_mm, waypoint, x, y, yaw):
    c = Cdr()
    c.header(stamp_ns, "")
    c.u64(seq)
    c.u8(kind)
    c.f64(lift_height_mm)
    c.u32(waypoint)
    c.f64(x)
    c.f64(y)
    c.f64(yaw)
    return c


def pipeline_toml():
    fmt = lambda v: "[" + ", ".join(repr(float(x)) for x in v) + "]"
    pose = lambda p: "{ xyz_m = %s, rpy_deg = %s }" % (fmt(p[0]), fmt(p[1]))
    return f"""# A session written by tests/contract/write_session.py from docs/recording.md:
#   rigcal run --recording DIR --out OUT
#   rigcal solve-session --recording DIR/session.mcap --recorded-corners --out OUT

[pipeline]
name = "contract-session"
mode = "replay"

[runtime]
iceoryx2_prefix = "rigcal_contract_"
iceoryx2_root = "/tmp/rigcal-iceoryx2/contract-session"
out_dir = "out"

[board]
cols = {BOARD_COLS}
rows = {BOARD_ROWS}
square_m = {SQUARE_M}

[[cameras]]
id = "rgb"

[scene]
nominal_mount = {{ xyz_m = [0.0, 0.0, 0.0], rpy_deg = {fmt(NOMINAL_MOUNT_RPY)} }}
board = {{ cols = {BOARD_COLS}, rows = {BOARD_ROWS}, square_m = {SQUARE_M} }}

[scene.rig]
map_from_rig = {pose(MAP_FROM_RIG)}
lift_axis = {fmt(LIFT_AXIS)}
rig_from_board_at_zero = {pose(RIG_FROM_BOARD_AT_ZERO)}
height_range_m = {fmt(HEIGHT_RANGE_M)}

[scene.noise]
corner_px = {CORNER_NOISE_PX}
loc_xy_m = {LOC_NOISE[0]}
loc_yaw_deg = {math.degrees(LOC_NOISE[1])}
odom_xy_m = {ODOM_NOISE[0]}
odom_yaw_deg = {math.degrees(ODOM_NOISE[1])}
lift_m = 0.0001

[nodes.replay]
kind = "replay"
params = {{ source = "session.mcap", pace = "lockstep", ack_timeout_ms = 3000 }}
inputs = {{ ack = "solver/acks" }}
outputs.corners = {{ type = "Corners", queue_depth = 2, subscribers = 2 }}
outputs.depth = {{ type = "Frame", max_bytes = {WIDTH * HEIGHT * 2}, queue_depth = 2, subscribers = 2 }}
outputs.poses = {{ type = "Pose", queue_depth = 16, subscribers = 2 }}
outputs.lift = {{ type = "LiftState", queue_depth = 16, subscribers = 2 }}
outputs.commands = {{ type = "Command", queue_depth = 16, subscribers = 2 }}

[nodes.solver]
kind = "solver"
restart = "on-failure"
params = {{ model = "brown5", reference = "rgb" }}
inputs = {{ corners = "replay/corners", depth = "replay/depth", poses = "replay/poses", lift = "replay/lift", commands = "replay/commands" }}
outputs.result = {{ type = "CalibrationResult", max_bytes = 1048576, queue_depth = 8, subscribers = 2, history = 8 }}
outputs.acks = {{ type = "Ack", queue_depth = 16, subscribers = 2 }}

[nodes.publisher]
kind = "publisher"
inputs = {{ result = "solver/result" }}
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    pipeline = pipeline_toml()
    (args.out / "pipeline.toml").write_text(pipeline)

    map_from_rig = Pose3.of(*MAP_FROM_RIG)
    rig_from_board0 = Pose3.of(*RIG_FROM_BOARD_AT_ZERO)
    base_from_camera = Pose3.of(*TRUE_MOUNT)
    # Wheel odometry's frame: anywhere in the map (only differences count).
    odom_from_map = Pose3.planar(-0.4, 0.3, math.radians(20.0))
    board_points = [[c * SQUARE_M, r * SQUARE_M, 0.0] for r in range(BOARD_ROWS) for c in range(BOARD_COLS)]

    w = McapWriter(args.out / "session.mcap")
    t = 1_000_000_000
    seq = {"frame": 0, "command": 0, "lift": 0, "map": 0, "odom": 0}

    def nxt(stream):
        seq[stream] += 1
        return seq[stream]

    views = 0
    for wi, (wx, wy, wyaw_deg) in enumerate(WAYPOINTS):
        for turn in TURNS_DEG:
            yaw = math.radians(wyaw_deg + turn)
            true_base = Pose3.planar(wx, wy, yaw)
            t += 5_000_000_000
            s = nxt("command")
            w.message("/rigcal/commands", s, t, command_msg(t, s, 3, 0.0, wi, wx, wy, yaw))
            t += 2_000_000_000
            lx = wx + rng.gauss(0.0, LOC_NOISE[0])
            ly = wy + rng.gauss(0.0, LOC_NOISE[0])
            lyaw = yaw + rng.gauss(0.0, LOC_NOISE[1])
            w.message("/rigcal/odom", nxt("map"), t, pose_msg(t, "map", lx, ly, lyaw, *LOC_NOISE))
            odom = odom_from_map * true_base
            ox = odom.t[0] + rng.gauss(0.0, ODOM_NOISE[0])
            oy = odom.t[1] + rng.gauss(0.0, ODOM_NOISE[0])
            oyaw = math.atan2(odom.r[1][0], odom.r[0][0]) + rng.gauss(0.0, ODOM_NOISE[1])
            w.message("/rigcal/odom", nxt("odom"), t, pose_msg(t, "odom", ox, oy, oyaw, *ODOM_NOISE))
            for h in LIFT_HEIGHTS_M:
                t += 1_000_000_000
                s = nxt("command")
                w.message("/rigcal/commands", s, t, command_msg(t, s, 2, h * 1e3, wi, lx, ly, lyaw))
                t += 500_000_000
                s = nxt("lift")
                w.message("/rigcal/lift/state", s, t, lift_msg(t, s, h * 1e3, 2))
                t += 500_000_000
                s = nxt("lift")
                w.message("/rigcal/lift/state", s, t, lift_msg(t, s, h * 1e3, 1))
                t += 100_000_000
                s = nxt("command")
                w.message("/rigcal/commands", s, t, command_msg(t, s, 1, h * 1e3, wi, lx, ly, lyaw))
                t += 50_000_000
                lift = Pose3(rot_rpy(0, 0, 0), [a * h for a in LIFT_AXIS])
                map_from_board = map_from_rig * lift * rig_from_board0
                camera_from_board = (true_base * base_from_camera).inverse() * map_from_board
                points = []
                for p in board_points:
                    px = project(camera_from_board.apply(p))
                    if px is not None and 0 <= px[0] <= WIDTH - 1 and 0 <= px[1] <= HEIGHT - 1:
                        px = (px[0] + rng.gauss(0.0, CORNER_NOISE_PX), px[1] + rng.gauss(0.0, CORNER_NOISE_PX))
                    else:
                        px = None
                    points.append(px)
                frame = seq["frame"]
                seq["frame"] += 1
                w.message("/rigcal/rgb/corners", frame, t, corners_msg(t, frame, points))
                w.message("/rigcal/depth/image_raw", frame, t, depth_msg(t, camera_from_board))
                views += 1
    # After the messages: the doc says the reader finds it anywhere.
    w.metadata("rigcal", {"pipeline.toml": pipeline, "pipeline_name": "contract-session", "format_version": "1"})
    w.close()
    print(f"{views} views at {len(WAYPOINTS) * len(TURNS_DEG)} stations -> {args.out / 'session.mcap'}")


if __name__ == "__main__":
    main()
