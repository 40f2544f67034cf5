"""Stand-in robot: publishes /odom (nav_msgs/msg/Odometry) and /amcl_pose
(geometry_msgs/msg/PoseWithCovarianceStamped) as rmw_zenoh would (keys,
attachment, liveliness tokens), then vanishes. Writes what it sent that the
ingest node must pass on to OUT.json.

usage: ros2_odometry_peer.py LISTEN_ENDPOINT OUT.json first|again

`first` mixes bad input in (malformed CDR, a wrong type hash, a NaN pose, a
jump); `again` is the robot coming back: good poses that continue where
`first` ended.
"""

import json
import math
import sys
import time

import numpy as np

from ros2_peer_common import TYPESTORE, attachment, key, session, wait_for_token

listen, out_path, phase = sys.argv[1], sys.argv[2], sys.argv[3]
T = TYPESTORE.types
Odometry = T["nav_msgs/msg/Odometry"]
PwcS = T["geometry_msgs/msg/PoseWithCovarianceStamped"]
Header = T["std_msgs/msg/Header"]
Time = T["builtin_interfaces/msg/Time"]
PwC = T["geometry_msgs/msg/PoseWithCovariance"]
TwC = T["geometry_msgs/msg/TwistWithCovariance"]
Pose = T["geometry_msgs/msg/Pose"]
Point = T["geometry_msgs/msg/Point"]
Quat = T["geometry_msgs/msg/Quaternion"]
Twist = T["geometry_msgs/msg/Twist"]
Vec3 = T["geometry_msgs/msg/Vector3"]


def header(frame):
    ns = time.time_ns()
    return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame), ns


def pose_with_cov(x, y, yaw, cov_scale):
    q = Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    cov = np.array([cov_scale * (i + 1) for i in range(36)], dtype=np.float64)
    return PwC(pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=q), covariance=cov)


def odometry(x, y, yaw):
    h, ns = header("odom")
    zero = Twist(linear=Vec3(x=0.0, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.0))
    msg = Odometry(header=h, child_frame_id="base_link", pose=pose_with_cov(x, y, yaw, 1e-3),
                   twist=TwC(twist=zero, covariance=np.zeros(36)))
    return bytes(TYPESTORE.serialize_cdr(msg, "nav_msgs/msg/Odometry")), ns


def amcl(x, y, yaw):
    h, ns = header("map")
    msg = PwcS(header=h, pose=pose_with_cov(x, y, yaw, 1e-2))
    return bytes(TYPESTORE.serialize_cdr(msg, "geometry_msgs/msg/PoseWithCovarianceStamped")), ns


sess = session(listen=listen)
zid = str(sess.zid())
live = sess.liveliness()
node_token = live.declare_token(f"@ros2_lv/0/{zid}/0/0/NN/%/%/fake_robot")
odom_key = key(0, "/odom", "nav_msgs/msg/Odometry")
amcl_key = key(0, "/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped")
tokens = [
    live.declare_token(f"@ros2_lv/0/{zid}/0/1/MP/%/%/fake_robot/%odom/"
                       f"nav_msgs::msg::dds_::Odometry_/{odom_key.rsplit('/', 1)[1]}/::,10:,:,:,,"),
    live.declare_token(f"@ros2_lv/0/{zid}/0/2/MP/%/%/fake_robot/%amcl_pose/"
                       f"geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/{amcl_key.rsplit('/', 1)[1]}/:1:,1:,:,:,,"),
]
# Our ingest node announces its subscriptions (what `ros2 topic list` reads);
# wait until both are there, as a publisher's matching would.
found = [wait_for_token(sess, f"@ros2_lv/0/*/*/*/MS/%/%/*/%{t}/**", 60) for t in ("odom", "amcl_pose")]
print("peer: found subscriber tokens", found, flush=True)
time.sleep(0.5)

sent = {"odom": [], "map": []}
seq = {"odom": 0, "map": 0}


def put(stream, k, cdr, ns, x, y, yaw, record=True):
    seq[stream] += 1
    sess.put(k, cdr, attachment=attachment(seq[stream]))
    if record:
        sent[stream].append({"stamp_ns": ns, "x": x, "y": y, "yaw": yaw})
    time.sleep(0.05)


x0 = 0.0 if phase == "first" else 25.2
for i in range(5):
    x, y, yaw = x0 + 0.1 * i, 0.05 * i, 0.02 * i
    cdr, ns = odometry(x, y, yaw)
    put("odom", odom_key, cdr, ns, x, y, yaw)
    cdr, ns = amcl(x + 1.0, y + 2.0, yaw)
    put("map", amcl_key, cdr, ns, x + 1.0, y + 2.0, yaw)

if phase == "first":
    # Bad input: each must be reported by name, and the node must keep going.
    cdr, ns = odometry(0.5, 0.25, 0.1)
    put("odom", odom_key, cdr[:40], ns, 0, 0, 0, record=False)  # malformed CDR (truncated)
    wrong = key(0, "/odom", "nav_msgs/msg/Odometry", "RIHS01_" + "0" * 64)
    put("odom", wrong, cdr, ns, 0, 0, 0, record=False)  # another type hash
    cdr, ns = odometry(float("nan"), 0.25, 0.1)
    put("odom", odom_key, cdr, ns, 0, 0, 0, record=False)  # NaN: dropped
    cdr, ns = odometry(25.0, 0.25, 0.1)
    put("odom", odom_key, cdr, ns, 25.0, 0.25, 0.1)  # a jump: passed on, flagged
    cdr, ns = odometry(25.1, 0.3, 0.1)
    put("odom", odom_key, cdr, ns, 25.1, 0.3, 0.1)  # still running afterwards

time.sleep(1.0)
with open(out_path, "w") as f:
    json.dump(sent, f)
print("peer: sent", {k: len(v) for k, v in sent.items()}, "then vanishing", flush=True)
# Vanish as a crashed robot would: the session goes, its tokens with it.
sess.close()
