#!/usr/bin/env python3
"""Make the committed corner fixtures of the bundled OpenCV stereo images.

Run once (needs `pip install opencv-python-headless`, never a product
dependency):

    python3 tools/bench/opencv_corners.py data/opencv-stereo-640x480 data/fixtures

For `left` and `right` it writes
  - `opencv-<side>-corners.json`: corners.json (rigcal's format) from
    cv2.findChessboardCorners (9x6) + cv2.cornerSubPix (11x11 window,
    30 iterations / 0.001 px), OpenCV's own sample settings;
  - `opencv-<side>-calibration.json`: cv2.calibrateCamera on exactly those
    corners (default flags, 5 coefficients, 30 mm squares): the reference
    rigcal's solver must match.
"""
import glob
import json
import os
import sys

import cv2
import numpy as np

COLS, ROWS, SQUARE = 9, 6, 0.03


def main(src, dst):
    for side in ("left", "right"):
        paths = sorted(glob.glob(os.path.join(src, f"{side}*.jpg")))
        views, objp_all, imgp_all = [], [], []
        size = None
        objp = np.zeros((ROWS * COLS, 3), np.float32)
        objp[:, :2] = np.mgrid[0:COLS, 0:ROWS].T.reshape(-1, 2) * SQUARE
        for p in paths:
            img = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
            size = (img.shape[1], img.shape[0])
            ok, corners = cv2.findChessboardCorners(img, (COLS, ROWS))
            name = os.path.basename(p)
            if not ok:
                views.append({"name": name, "corners": [None] * (COLS * ROWS)})
                continue
            corners = cv2.cornerSubPix(
                img, corners, (11, 11), (-1, -1),
                (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001))
            pts = corners.reshape(-1, 2).astype(float)
            views.append({"name": name, "corners": [[float(x), float(y)] for x, y in pts]})
            objp_all.append(objp.astype(np.float64))
            imgp_all.append(pts.reshape(-1, 1, 2))
        doc = {"image_size": list(size),
               "board": {"cols": COLS, "rows": ROWS, "square_m": SQUARE},
               "views": views}
        with open(os.path.join(dst, f"opencv-{side}-corners.json"), "w") as f:
            json.dump(doc, f, indent=1)
        rms, K, dist, _, _ = cv2.calibrateCamera(objp_all, imgp_all, size, None, None)
        ref = {"opencv_version": cv2.__version__, "rms_px": rms,
               "camera_matrix": K.tolist(), "distortion": dist.ravel().tolist(),
               "views": len(objp_all)}
        with open(os.path.join(dst, f"opencv-{side}-calibration.json"), "w") as f:
            json.dump(ref, f, indent=1)
        print(side, len(objp_all), "views, rms", rms, "fx", K[0, 0])


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
