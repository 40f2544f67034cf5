#!/usr/bin/env python3
"""Where rigcal's corners and OpenCV's cornerSubPix disagree on the bundled
real images, which one the camera model believes.

There is no ground truth for real images, so the arbiter is OpenCV's own
calibration: cv2.calibrateCamera on OpenCV's corners (the committed
fixture, findChessboardCorners + cornerSubPix 11x11), and each view's pose
from it. Both corner sets are compared with that model's projection of the
board; a corner that sits on the true X-junction has the smaller residual,
even though the model was fitted to the other set.

    cargo build --release -p rigcal
    python3 tools/bench/real_corners_vs_opencv.py [--min-gap 0.5]

Prints, per disagreeing corner (residual gap over --min-gap px), both
residuals, then how often each side is the closer one.
"""
import argparse
import json
import os
import subprocess

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
DATA = os.path.join(ROOT, "data", "opencv-stereo-640x480")
COLS, ROWS, SQUARE = 9, 6, 0.03


def rigcal_corners(side):
    files = sorted(f for f in os.listdir(DATA) if f.startswith(side) and f.endswith(".jpg"))
    out = subprocess.run(
        [os.path.join(ROOT, "target", "release", "rigcal"), "detect", "--board", "9x6", "--json"]
        + [os.path.join(DATA, f) for f in files],
        check=True, capture_output=True, text=True,
    ).stdout
    return {v["name"]: v["corners"] for v in json.loads(out)["views"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--min-gap", type=float, default=0.5)
    a = ap.parse_args()
    obj = np.array([[c * SQUARE, r * SQUARE, 0] for r in range(ROWS) for c in range(COLS)], np.float32)
    wins = {"rigcal": 0, "opencv": 0}
    for side in ("left", "right"):
        ours = rigcal_corners(side)
        ref = json.load(open(os.path.join(ROOT, "data", "fixtures", f"opencv-{side}-corners.json")))
        names = [v["name"] for v in ref["views"]]
        pts = [np.array(v["corners"], np.float32) for v in ref["views"]]
        rms, K, D, rvecs, tvecs = cv2.calibrateCamera([obj] * len(pts), pts, (640, 480), None, None)
        print(f"{side}: OpenCV calibration on OpenCV's corners, RMS {rms:.3f} px")
        for name, r, t, cv_pts in zip(names, rvecs, tvecs, pts):
            proj = cv2.projectPoints(obj, r, t, K, D)[0].reshape(-1, 2)
            e_cv = np.linalg.norm(proj - cv_pts, axis=1)
            o = np.array([c if c else [np.nan, np.nan] for c in ours[name]])
            e_ours = np.linalg.norm(proj - o, axis=1)
            for i in np.flatnonzero(np.abs(e_cv - e_ours) > a.min_gap):
                closer = "rigcal" if e_ours[i] < e_cv[i] else "opencv"
                wins[closer] += 1
                print(f"  {name} corner {i}: OpenCV {e_cv[i]:.2f} px, rigcal {e_ours[i]:.2f} px -> {closer}")
    print(f"closer to OpenCV's own model: rigcal {wins['rigcal']}, OpenCV {wins['opencv']}")


if __name__ == "__main__":
    main()
