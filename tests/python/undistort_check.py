"""rigcal undistort against OpenCV's cv2.undistort on the same pixels.

Usage: undistort_check.py RIGCAL CALIBRATION_JSON WORK_DIR IMAGE...

The images are first decoded by OpenCV and written as PNG, so that both
sides resample identical pixels (JPEG decoders differ by a grey level here
and there). Then `rigcal undistort` runs on the PNGs, and each result is
compared with cv2.undistort(image, K, D) on the same camera matrix and
distortion (both keep K). Prints the RMS and largest difference per image
in grey levels; exits 1 when an RMS is above 0.5.
"""

import json
import os
import subprocess
import sys

import cv2
import numpy as np

LIMIT_RMS = 0.5


def main() -> int:
    rigcal, cal_path, work, images = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
    with open(cal_path) as f:
        cal = json.load(f)
    if cal["model"] not in ("brown5", "brown8"):
        print(f"model {cal['model']}: this check covers cv2.undistort's models only")
        return 1
    k = np.array(cal["camera_matrix"], dtype=np.float64)
    d = np.array(cal["distortion"], dtype=np.float64)
    src = os.path.join(work, "png")
    out = os.path.join(work, "rigcal")
    os.makedirs(src, exist_ok=True)
    pngs = []
    for p in images:
        img = cv2.imread(p, cv2.IMREAD_UNCHANGED)
        if img is None:
            print(f"{p}: OpenCV cannot read it")
            return 1
        q = os.path.join(src, os.path.splitext(os.path.basename(p))[0] + ".png")
        cv2.imwrite(q, img)
        pngs.append(q)
    subprocess.run([rigcal, "undistort", cal_path, *pngs, "--out", out], check=True)
    worst = 0.0
    for q in pngs:
        img = cv2.imread(q, cv2.IMREAD_UNCHANGED)
        ref = cv2.undistort(img, k, d)
        ours = cv2.imread(os.path.join(out, os.path.basename(q)), cv2.IMREAD_UNCHANGED)
        if ours is None or ours.shape != ref.shape:
            print(f"{q}: rigcal wrote no image of shape {ref.shape}")
            return 1
        diff = ours.astype(np.float64) - ref.astype(np.float64)
        rms = float(np.sqrt(np.mean(diff**2)))
        worst = max(worst, rms)
        print(f"{os.path.basename(q)}: rms {rms:.3f} grey levels, max {np.abs(diff).max():.0f}")
    print(f"worst rms {worst:.3f} grey levels over {len(pngs)} image(s) (limit {LIMIT_RMS}); OpenCV {cv2.__version__}")
    return 0 if worst <= LIMIT_RMS else 1


if __name__ == "__main__":
    sys.exit(main())
