#!/usr/bin/env python3
"""rigcal's chessboard detector against OpenCV's, side by side in one run.

    python3 tools/bench/detect_vs_opencv.py [--rounds 3] [--out target/detect-bench] [--bench-bin PATH]

Needs `pip install opencv-python-headless numpy` (a benchmark dependency,
never a product one). Steps:

1. `cargo run --release -p rigcal-detect --example detect_bench -- OUT
   data/opencv-stereo-640x480` renders the issue's sets into OUT (15 clean
   and 15 hard 1280x720 views of a 9x6 board through k1 = -0.28; 15
   steep-clean and 15 steep-hard views of a smaller board tilted 30 to 60
   degrees with cluttered backgrounds, JPEG and motion blur, see
   `rigcal_detect::render::steep_set`; 5 noisy flat, 5 cluttered, 5
   line-cluttered, 5 sharp line-cluttered (JPEG) and 5 densely
   line-cluttered frames without a board (long thin segments over filled
   shapes, some with grey ramps); PGM + truth.json) and times
   our detector on them and on the 26 bundled OpenCV images (one thread,
   median of 7 runs per image), writing ours.json.
2. OpenCV (one thread) on the same files: findChessboardCorners (default
   flags) timed, then cornerSubPix (11x11, 30 it / 0.001) for accuracy;
   findChessboardCornersSB for accuracy; on frames without a board
   findChessboardCorners with and without CALIB_CB_FAST_CHECK.
3. Steps 1 (timing only, images reused) and 2 alternate for --rounds
   rounds, so both detectors see the same machine load; per image the
   median over rounds of each per-round median is used.

Prints per set: detections (ours = all 54 corners; ocv =
findChessboardCorners; SB = findChessboardCornersSB), median time of each
and their ratio, corner
error against ground truth (RMS, worst) and, for the OpenCV images, the
median distance of our corners to OpenCV's cornerSubPix corners.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import cv2
import numpy as np

COLS, ROWS = 9, 6
SETS = ["clean", "hard", "steep-clean", "steep-hard", "flat", "clutter", "lines", "lines-sharp", "dense", "real"]
BOARDLESS = ("flat", "clutter", "lines", "lines-sharp", "dense")
REPEATS = 7
SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def median(v):
    return float(np.median(v)) if len(v) else float("nan")


def timed(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return median(ts), out


def errors(found, truth):
    """Distances between detected and true corners (row-major lists with
    None); OpenCV may label a 9x6 board turned by 180 degrees, so both
    orders are tried."""
    if found is None or truth is None:
        return []
    best = None
    for cand in (found, found[::-1]):
        d = [float(np.hypot(a[0] - b[0], a[1] - b[1])) for a, b in zip(cand, truth) if a is not None and b is not None]
        if best is None or (d and np.median(d) < np.median(best)):
            best = d
    return best or []


def opencv_run(path, kind, repeats):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    r = {}
    if kind in BOARDLESS:
        r["ms_fast"], (ok, _) = timed(lambda: cv2.findChessboardCorners(img, (COLS, ROWS), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK), repeats)
        r["found"] = bool(ok)
        return r
    r["ms"], (ok, c) = timed(lambda: cv2.findChessboardCorners(img, (COLS, ROWS)), repeats)
    r["found"] = bool(ok)
    if ok:
        c = cv2.cornerSubPix(img, c.copy(), (11, 11), (-1, -1), SUBPIX)
        r["corners"] = [[float(x), float(y)] for x, y in np.asarray(c).reshape(-1, 2)]
    if kind != "real":
        ok2, c2 = cv2.findChessboardCornersSB(img, (COLS, ROWS))
        r["found_sb"] = bool(ok2)
        if ok2:
            r["corners_sb"] = [[float(x), float(y)] for x, y in np.asarray(c2).reshape(-1, 2)]
    return r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default="target/detect-bench")
    ap.add_argument("--real", default="data/opencv-stereo-640x480")
    ap.add_argument("--bench-bin", help="a built detect_bench to run instead of `cargo run` (e.g. an older build, for before/after figures)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    os.makedirs(args.out, exist_ok=True)
    if args.bench_bin:
        cmd = [args.bench_bin, args.out, args.real]
    else:
        cmd = ["cargo", "run", "--quiet", "--release", "-p", "rigcal-detect", "--example", "detect_bench", "--", args.out, args.real]
    ours_rounds, cv_rounds = [], []
    for k in range(args.rounds):
        env = dict(os.environ)
        if k > 0:
            env["DETECT_BENCH_REUSE"] = "1"
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        ours = {v["name"]: v for v in json.load(open(os.path.join(args.out, "ours.json")))["views"]}
        ours_rounds.append(ours)
        cv = {}
        for name, v in ours.items():
            path = name if os.path.isabs(name) or os.path.exists(name) else os.path.join(args.out, name)
            cv[name] = opencv_run(path, v["set"], REPEATS)
        cv_rounds.append(cv)
        print(f"round {k + 1}/{args.rounds} done", file=sys.stderr)
    truth = {v["name"]: v["corners"] for v in json.load(open(os.path.join(args.out, "truth.json")))["views"]}
    names = list(ours_rounds[0].keys())
    # OpenCV without FAST_CHECK on frames without a board: seconds per
    # frame, so once.
    slow = {}
    for name in names:
        if ours_rounds[0][name]["set"] in BOARDLESS:
            img = cv2.imread(os.path.join(args.out, name), cv2.IMREAD_GRAYSCALE)
            slow[name], _ = timed(lambda: cv2.findChessboardCorners(img, (COLS, ROWS)), 1)

    print()
    print("rigcal-detect vs OpenCV %s, one thread each, %d rounds x %d runs per image (medians)" % (cv2.__version__, args.rounds, REPEATS))
    header = f"{'set':11} {'n':>3} {'ours':>5} {'ocv':>5} {'SB':>3} {'ours ms':>8} {'ocv ms':>8} {'ratio':>6} | {'ours rms':>8} {'worst':>6} | {'ocv+subpix rms':>14} {'worst':>6} | {'ocvSB rms':>9} {'worst':>6}"
    print(header)
    print("-" * len(header))
    for s in SETS:
        group = [n for n in names if ours_rounds[0][n]["set"] == s]
        if not group:
            continue
        ours_ms = [median([r[n]["ms"] for r in ours_rounds]) for n in group]
        ours_found = sum(1 for n in group if ours_rounds[0][n]["found"])
        if s in BOARDLESS:
            cv_ms = [median([r[n]["ms_fast"] for r in cv_rounds]) for n in group]
            cv_found = sum(1 for n in group if cv_rounds[0][n]["found"])
            print(f"{s:11} {len(group):>3} {ours_found:>5} {cv_found:>5} {'':>3} {median(ours_ms):>8.2f} {median(cv_ms):>8.2f} {median(ours_ms) / median(cv_ms):>6.2f} | (OpenCV FAST_CHECK; without it: median {median([slow[n] for n in group]):.0f} ms, max {max(slow[n] for n in group):.0f} ms)")
            continue
        cv_ms = [median([r[n]["ms"] for r in cv_rounds]) for n in group]
        cv_found = sum(1 for n in group if cv_rounds[0][n]["found"])
        if s == "real":
            d = []
            for n in group:
                d += errors(ours_rounds[0][n]["corners"], cv_rounds[0][n].get("corners"))
            full = sum(1 for n in group if ours_rounds[0][n]["count"] == COLS * ROWS)
            print(f"{s:11} {len(group):>3} {ours_found:>5} {cv_found:>5} {'':>3} {median(ours_ms):>8.2f} {median(cv_ms):>8.2f} {median(ours_ms) / median(cv_ms):>6.2f} | all {COLS * ROWS} corners in {full}/{len(group)}; median distance to OpenCV cornerSubPix {median(d):.4f} px (max {max(d):.3f})")
            continue
        e_ours, e_cv, e_sb = [], [], []
        for n in group:
            t = truth[n]
            e_ours += errors(ours_rounds[0][n]["corners"], t)
            e_cv += errors(cv_rounds[0][n].get("corners"), t)
            e_sb += errors(cv_rounds[0][n].get("corners_sb"), t)
        rms = lambda e: float(np.sqrt(np.mean(np.square(e)))) if e else float("nan")
        mx = lambda e: max(e) if e else float("nan")
        sb_found = sum(1 for n in group if cv_rounds[0][n].get("found_sb"))
        print(f"{s:11} {len(group):>3} {ours_found:>5} {cv_found:>5} {sb_found:>3} {median(ours_ms):>8.2f} {median(cv_ms):>8.2f} {median(ours_ms) / median(cv_ms):>6.2f} | {rms(e_ours):>8.4f} {mx(e_ours):>6.3f} | {rms(e_cv):>14.4f} {mx(e_cv):>6.3f} | {rms(e_sb):>9.4f} {mx(e_sb):>6.3f}")
    print("ratio = ours / OpenCV findChessboardCorners (default flags; FAST_CHECK on frames without a board). Errors against the renderer's exact corners, px.")


if __name__ == "__main__":
    main()
