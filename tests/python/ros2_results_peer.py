"""Stand-in ROS 2 tool: subscribes to our CameraInfo (one per camera) and
/tf_static as rmw_zenoh's transient-local subscriptions do (zenoh-ext
AdvancedSubscriber with late-publisher detection and history), decodes them
with rosbags' CDR deserializer and writes what it got to OUT.json.

usage: ros2_results_peer.py (--listen|--connect) ENDPOINT OUT.json CAMERA...
"""

import json
import sys
import threading
import time

import zenoh
import zenoh.ext

from ros2_peer_common import TYPESTORE, graph, key, parse_attachment, session

mode, endpoint, out_path, cameras = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
sess = session(listen=endpoint) if mode == "--listen" else session(connect=endpoint)
print("peer: ready", flush=True)

got = {"camera_info": {}, "tf_static": None}
lock = threading.Lock()
done = threading.Event()


def check_done():
    if len(got["camera_info"]) == len(cameras) and got["tf_static"] is not None:
        done.set()


def attachment_of(sample):
    """What rmw_zenoh's subscriber reads of the attachment (it drops samples
    whose attachment does not parse), or the parse error."""
    try:
        seq, stamp, gid = parse_attachment(sample)
        return {"seq": seq, "age_s": (time.time_ns() - stamp) / 1e9, "gid_len": len(gid)}
    except Exception as e:  # noqa: BLE001 - reported to the test, which fails on it
        return {"error": str(e)}


def on_info(camera):
    def cb(sample):
        msg = TYPESTORE.deserialize_cdr(bytes(sample.payload.to_bytes()), "sensor_msgs/msg/CameraInfo")
        with lock:
            got["camera_info"][camera] = {
                "frame_id": msg.header.frame_id,
                "width": int(msg.width),
                "height": int(msg.height),
                "distortion_model": msg.distortion_model,
                "d": [float(v) for v in msg.d],
                "k": [float(v) for v in msg.k],
                "p": [float(v) for v in msg.p],
                "attachment": attachment_of(sample),
            }
            check_done()
    return cb


def on_tf(sample):
    msg = TYPESTORE.deserialize_cdr(bytes(sample.payload.to_bytes()), "tf2_msgs/msg/TFMessage")
    with lock:
        got["tf_static_attachment"] = attachment_of(sample)
        got["tf_static"] = [
            {
                "parent": t.header.frame_id,
                "child": t.child_frame_id,
                "t": [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                "q": [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w],
            }
            for t in msg.transforms
        ]
        check_done()


history = zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1)
subs = [
    zenoh.ext.declare_advanced_subscriber(
        sess, key(0, f"/rigcal/{c}/camera_info", "sensor_msgs/msg/CameraInfo"), on_info(c), history=history)
    for c in cameras
]
subs.append(zenoh.ext.declare_advanced_subscriber(
    sess, key(0, "/tf_static", "tf2_msgs/msg/TFMessage"), on_tf, history=history))

if not done.wait(180):
    print("peer: timed out; got", got, flush=True)
    sys.exit(1)
time.sleep(0.5)  # a later, complete /tf_static replaces an early one
# What `ros2 topic list -v` would show, and the hashes rosbags computes for
# the types (Jazzy's definitions), to compare with our tokens' hashes.
got["graph"] = graph(sess)
got["hashes"] = {t: TYPESTORE.hash_rihs01(t) for t in ("sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage")}
with lock, open(out_path, "w") as f:
    json.dump(got, f)
print("peer: got", len(got["camera_info"]), "CameraInfo and", len(got["tf_static"]), "transforms", flush=True)
for s in subs:
    s.undeclare()
sess.close()
