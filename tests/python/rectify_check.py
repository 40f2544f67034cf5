"""`rigcal undistort` on a stereo result, checked against OpenCV.

Usage: rectify_check.py RIGCAL RESULT_DIR WORK_DIR COLS ROWS IMAGE...

RESULT_DIR is a pipeline out directory with two cameras calibrated together
(a `stereo` entry). The images (both cameras' files, named with the camera
ids, e.g. left03.jpg and right03.jpg) are decoded by OpenCV and written as
PNG first, so both sides resample identical pixels; then `rigcal undistort`
rectifies the pairs side by side. Two checks per pair:

1. against OpenCV's own rectification of the same calibration
   (cv2.stereoRectify with its defaults, cv2.initUndistortRectifyMap,
   cv2.remap): RMS difference of the pixels, guide-line rows excluded;
2. the epipolar property, with OpenCV's chessboard detector: a board corner
   lies on the same row in both halves, and the rows differ no more than in
   OpenCV's rectified pair.

Exits 1 when an RMS is above 0.5 grey levels, when fewer than half of the
pairs had the board found in both halves, or when our median or largest
row difference exceeds OpenCV's by more than 0.05 px.
"""

import glob
import json
import os
import subprocess
import sys

import cv2
import numpy as np


def corners(gray, size):
    ok, c = cv2.findChessboardCorners(gray, size)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.001)
    return cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), crit).reshape(-1, 2)


def row_differences(pair, size):
    w = pair.shape[1] // 2
    left, right = corners(pair[:, :w], size), corners(pair[:, w:], size)
    if left is None or right is None:
        return None
    if np.linalg.norm(left[0] - right[0]) > np.linalg.norm(left[0] - right[-1]):
        right = right[::-1]
    return np.abs(left[:, 1] - right[:, 1])


def load(path):
    with open(path) as f:
        return json.load(f)


def main() -> int:
    rigcal, result, work = sys.argv[1:4]
    size = (int(sys.argv[4]), int(sys.argv[5]))
    images = sys.argv[6:]
    cams = {}
    for p in glob.glob(os.path.join(result, "*", "calibration.json")):
        cams[os.path.basename(os.path.dirname(p))] = load(p)
    stereo = [
        (e["parent"][7:], cid, e)
        for cid, c in cams.items()
        for e in c["extrinsics"]
        if e["method"] == "stereo"
    ]
    if not stereo:
        print(f"{result}: no stereo entry")
        return 1
    lid, rid, entry = stereo[0]
    k = {c: np.array(cams[c]["camera_matrix"]) for c in (lid, rid)}
    d = {c: np.array(cams[c]["distortion"]) for c in (lid, rid)}
    w, h = cams[lid]["image_size"]
    right_from_left = np.linalg.inv(np.array(entry["matrix"]))
    r1, r2, p1, p2, _q, _, _ = cv2.stereoRectify(
        k[lid], d[lid], k[rid], d[rid], (w, h),
        right_from_left[:3, :3].copy(), right_from_left[:3, 3].reshape(3, 1).copy(),
    )
    maps = {
        lid: cv2.initUndistortRectifyMap(k[lid], d[lid], r1, p1, (w, h), cv2.CV_32FC1),
        rid: cv2.initUndistortRectifyMap(k[rid], d[rid], r2, p2, (w, h), cv2.CV_32FC1),
    }

    src = os.path.join(work, "png")
    out = os.path.join(work, "rectified")
    os.makedirs(src, exist_ok=True)
    for p in images:
        img = cv2.imread(p, cv2.IMREAD_UNCHANGED)
        if img is None:
            print(f"{p}: OpenCV cannot read it")
            return 1
        cv2.imwrite(os.path.join(src, os.path.splitext(os.path.basename(p))[0] + ".png"), img)
    subprocess.run([rigcal, "undistort", result, src, "--out", out], check=True)

    ours_dy, ref_dy, worst_rms, checked, pairs = [], [], 0.0, 0, 0
    for name in sorted(os.listdir(out)):
        if not name.endswith("_rectified.png"):
            continue
        key = name[: -len("_rectified.png")]
        pairs += 1
        ours = cv2.imread(os.path.join(out, name), cv2.IMREAD_COLOR)
        halves = []
        for cid in (lid, rid):
            img = cv2.imread(os.path.join(src, f"{cid}{key}.png"), cv2.IMREAD_GRAYSCALE)
            halves.append(cv2.remap(img, *maps[cid], cv2.INTER_LINEAR))
        ref = np.hstack(halves)
        gray = cv2.cvtColor(ours, cv2.COLOR_BGR2GRAY)
        guide = np.all(ours == [0, 220, 0], axis=2).all(axis=1)
        rows = ~guide
        rms = float(np.sqrt(np.mean((gray[rows].astype(float) - ref[rows].astype(float)) ** 2)))
        worst_rms = max(worst_rms, rms)
        # The guide lines are in the detector's way: take the row above.
        for y in np.nonzero(guide)[0]:
            gray[y] = gray[y - 1]
        a, b = row_differences(gray, size), row_differences(ref, size)
        if a is None or b is None:
            print(f"{name}: rms {rms:.3f} grey levels; the board was not found whole in both halves")
            continue
        checked += 1
        ours_dy.extend(a.tolist())
        ref_dy.extend(b.tolist())
        print(f"{name}: rms {rms:.3f} grey levels vs OpenCV; |dy| median {np.median(a):.3f} px (OpenCV {np.median(b):.3f}), max {a.max():.3f} ({b.max():.3f})")
    if pairs == 0 or checked * 2 < pairs:
        print(f"only {checked} of {pairs} pairs could be checked")
        return 1
    med, ref_med = float(np.median(ours_dy)), float(np.median(ref_dy))
    mx, ref_mx = float(np.max(ours_dy)), float(np.max(ref_dy))
    print(
        f"{pairs} pairs ({checked} with the board found): worst rms {worst_rms:.3f} grey levels vs OpenCV's rectification; "
        f"|dy| median {med:.3f} px (OpenCV {ref_med:.3f}), max {mx:.3f} px (OpenCV {ref_mx:.3f}); OpenCV {cv2.__version__}"
    )
    ok = worst_rms <= 0.5 and med <= ref_med + 0.05 and mx <= ref_mx + 0.05
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
