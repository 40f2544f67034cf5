#!/usr/bin/env python3
"""rigcal vs OpenCV calibrateCamera on the same synthetic corners.

    cargo build --release -p rigcal-bench
    python3 tools/bench/calib_compare.py [--trials 200]

Runs target/release/calib_accuracy (rigcal's Monte Carlo, which dumps every
trial's corners, truth and rigcal's estimate), then cv2.calibrateCameraExtended
(default flags, 5 coefficients) on exactly those corners, and prints both
side by side. OpenCV is a benchmark dependency only.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")


def opencv(doc):
    cols, rows, sq = doc["board"]["cols"], doc["board"]["rows"], doc["board"]["square_m"]
    grid = np.zeros((rows * cols, 3), np.float64)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * sq
    obj, img = [], []
    for v in doc["views"]:
        keep = [i for i, c in enumerate(v["corners"]) if c is not None]
        obj.append(grid[keep].astype(np.float32))
        img.append(np.array([v["corners"][i] for i in keep], np.float32).reshape(-1, 1, 2))
    out = cv2.calibrateCameraExtended(obj, img, tuple(doc["image_size"]), None, None)
    rms, K, dist, _, _, std_int = out[:6]
    return [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], std_int.ravel()[:4]


def speed():
    import time
    cv2.setNumThreads(1)
    exe = os.path.join(ROOT, "target", "release", "calib_speed")
    with tempfile.TemporaryDirectory() as tmp:
        dump = os.path.join(tmp, "sets.json")
        subprocess.run([exe, "--dump", dump], check=True)
        sets = json.load(open(dump))
    print(f"\n{'views':>5} {'rigcal ms':>10} {'OpenCV ms':>10} {'OpenCV/rigcal':>14}")
    for doc in sets:
        cols, rows, sq = doc["board"]["cols"], doc["board"]["rows"], doc["board"]["square_m"]
        grid = np.zeros((rows * cols, 3), np.float32)
        grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * sq
        obj = [grid for _ in doc["views"]]
        img = [np.array(v["corners"], np.float32).reshape(-1, 1, 2) for v in doc["views"]]
        times = []
        for _ in range(7 if len(obj) > 50 else 21):
            t0 = time.perf_counter()
            cv2.calibrateCamera(obj, img, tuple(doc["image_size"]), None, None)
            times.append((time.perf_counter() - t0) * 1e3)
        cv_ms = float(np.median(times))
        print(f"{len(obj):5d} {doc['rigcal_ms']:10.3f} {cv_ms:10.3f} {cv_ms / doc['rigcal_ms']:14.1f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--speed", action="store_true", help="time rigcal and OpenCV instead")
    args = ap.parse_args()
    if args.speed:
        return speed()
    exe = os.path.join(ROOT, "target", "release", "calib_accuracy")
    with tempfile.TemporaryDirectory() as tmp:
        dump = os.path.join(tmp, "trials.json")
        subprocess.run([exe, "--trials", str(args.trials), "--dump", dump], check=True)
        trials = json.load(open(dump))
    for exp in ("well_posed", "fronto_parallel"):
        rows = [t for t in trials if t["experiment"] == exp]
        e_cv, s_cv, e_rc, s_rc = [], [], [], []
        for t in rows:
            est, sd = opencv(t)
            truth = np.array(t["truth"][:4])
            e_cv.append(np.array(est) - truth)
            s_cv.append(sd)
            e_rc.append(np.array(t["rigcal"]["params"][:4]) - truth)
            s_rc.append(np.array(t["rigcal"]["std_dev"][:4]))
        e_cv, s_cv, e_rc, s_rc = map(np.array, (e_cv, s_cv, e_rc, s_rc))
        print(f"\n{exp}: {len(rows)} trials, same corners for both")
        print(f"{'':4} {'rigcal RMSE':>12} {'OpenCV RMSE':>12} {'rigcal sigma':>13} {'OpenCV sigma':>13}")
        for i, p in enumerate(["fx", "fy", "cx", "cy"]):
            print(f"{p:4} {np.sqrt(np.mean(e_rc[:, i]**2)):12.3f} {np.sqrt(np.mean(e_cv[:, i]**2)):12.3f}"
                  f" {np.sqrt(np.mean(s_rc[:, i]**2)):13.3f} {np.sqrt(np.mean(s_cv[:, i]**2)):13.3f}")
        r_rc = np.abs(e_rc[:, 0]) / s_rc[:, 0]
        r_cv = np.abs(e_cv[:, 0]) / s_cv[:, 0]
        print(f"|fx err|/sigma  rigcal: median {np.median(r_rc):.2f} max {r_rc.max():.2f}"
              f"   OpenCV: median {np.median(r_cv):.2f} max {r_cv.max():.2f}")


if __name__ == "__main__":
    sys.exit(main())
