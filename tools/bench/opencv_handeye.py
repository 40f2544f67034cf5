#!/usr/bin/env python3
"""OpenCV's calibrateHandEye (Park) on the bundled ETH hand-eye recordings.

    python3 tools/bench/opencv_handeye.py data data/fixtures

For each set it selects POSES camera poses evenly over the recording
(W_E rows 0, step, 2*step, ...), pairs each with the hand pose (B_H) nearest
in time (skipped beyond MAX_DT seconds), runs cv2.calibrateHandEye with
CALIB_HAND_EYE_PARK and writes `opencv-handeye-<set>.json`. The Rust test
shared/math/tests/handeye_eth.rs makes the same selection and compares.
"""
import json
import os
import sys

import cv2
import numpy as np

POSES = 40
MAX_DT = 0.01
SETS = {"sr300-arm": ("ethz-handeye-sr300-arm", "robot_arm"),
        "primesense-vicon": ("ethz-handeye-primesense-vicon", "prime_sense_1")}


def load(path):
    rows = []
    for line in open(path):
        v = [float(x) for x in line.split(",")]
        rows.append(v)
    return rows


def iso(v):
    x, y, z, qx, qy, qz, qw = v[1:8]
    R = cv2.Rodrigues(cv2.Rodrigues(quat_to_R(qx, qy, qz, qw))[0])[0]
    return R, np.array([x, y, z])


def quat_to_R(x, y, z, w):
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def main(data, out):
    for name, (folder, stem) in SETS.items():
        bh = load(os.path.join(data, folder, f"{stem}_B_H.csv"))
        we = load(os.path.join(data, folder, f"{stem}_W_E.csv"))
        times = np.array([r[0] for r in bh])
        step = len(we) // POSES
        Rg, tg, Rc, tc = [], [], [], []
        for k in range(POSES):
            e = we[k * step]
            j = int(np.argmin(np.abs(times - e[0])))
            if abs(times[j] - e[0]) > MAX_DT:
                continue
            R, t = iso(bh[j])          # hand (gripper) in base
            Rg.append(R); tg.append(t)
            R, t = iso(e)              # camera (eye) in world/target
            Rc.append(R.T); tc.append(-R.T @ t)  # target in camera
        R, t = cv2.calibrateHandEye(Rg, tg, Rc, tc, method=cv2.CALIB_HAND_EYE_PARK)
        doc = {"opencv_version": cv2.__version__, "method": "CALIB_HAND_EYE_PARK",
               "poses": POSES, "max_dt_s": MAX_DT, "pairs_used": len(Rg),
               "hand_from_camera_rotation": R.tolist(),
               "hand_from_camera_translation_m": t.ravel().tolist()}
        with open(os.path.join(out, f"opencv-handeye-{name}.json"), "w") as f:
            json.dump(doc, f, indent=1)
        print(name, len(Rg), "poses, t =", t.ravel())


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
