#!/usr/bin/env python3
"""OpenCV stereoCalibrate on the committed corner fixtures of the bundled
stereo pairs (data/fixtures/opencv-{left,right}-corners.json), for
comparison with rigcal's stereo baseline.

    python3 tools/bench/opencv_stereo.py
"""
import json
import os

import cv2
import numpy as np

FIX = os.path.join(os.path.dirname(__file__), "..", "..", "data", "fixtures")


def main():
    L = json.load(open(os.path.join(FIX, "opencv-left-corners.json")))
    R = json.load(open(os.path.join(FIX, "opencv-right-corners.json")))
    cols, rows, sq = L["board"]["cols"], L["board"]["rows"], L["board"]["square_m"]
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * sq
    obj, il, ir = [], [], []
    for a, b in zip(L["views"], R["views"]):
        if None in a["corners"] or None in b["corners"]:
            continue
        obj.append(grid)
        il.append(np.array(a["corners"], np.float32).reshape(-1, 1, 2))
        ir.append(np.array(b["corners"], np.float32).reshape(-1, 1, 2))
    size = tuple(L["image_size"])
    _, K1, d1, _, _ = cv2.calibrateCamera(obj, il, size, None, None)
    _, K2, d2, _, _ = cv2.calibrateCamera(obj, ir, size, None, None)
    rms, K1, d1, K2, d2, Rm, T, E, F = cv2.stereoCalibrate(
        obj, il, ir, K1, d1, K2, d2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS)
    print(f"OpenCV stereoCalibrate: {len(obj)} pairs, rms {rms:.3f} px, "
          f"T = {T.ravel()}, baseline {np.linalg.norm(T) * 1e3:.2f} mm")


if __name__ == "__main__":
    main()
