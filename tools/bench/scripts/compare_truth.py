#!/usr/bin/env python3
"""Compare a run's camera-to-base results with the simulation's truth.

usage: compare_truth.py OUT_DIR [CAMERA]

Reads OUT_DIR/summary.json, OUT_DIR/truth.json and
OUT_DIR/CAMERA/calibration.json (CAMERA: rgb) and prints, per method, the
error of x, y, z (mm) and roll, pitch, yaw (deg) against the truth, each
with error / reported standard deviation, and fx against the true fx.
The angles are the small rotation R_est R_true^T about the parent's (base's)
x, y, z axes, as the entries' std_dev is defined.
"""
import json
import math
import sys


def main():
    out = sys.argv[1]
    cam = sys.argv[2] if len(sys.argv) > 2 else "rgb"
    s = json.load(open(f"{out}/summary.json"))
    t = json.load(open(f"{out}/truth.json"))
    c = json.load(open(f"{out}/{cam}/calibration.json"))
    tm = next(e["matrix"] for e in t["extrinsics"] if e["child"] == f"camera_{cam}" and e["parent"] == "base")
    for e in s["extrinsics"]:
        if e["parent"] != "base":
            continue
        m = e["matrix"]
        d = [(m[i][3] - tm[i][3]) * 1e3 for i in range(3)]
        # R_est R_true^T, as a small rotation vector in the parent frame
        rel = [[sum(m[i][k] * tm[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        a = [math.degrees(v) for v in ((rel[2][1] - rel[1][2]) / 2, (rel[0][2] - rel[2][0]) / 2, (rel[1][0] - rel[0][1]) / 2)]
        sd = e["std_dev"]
        keys = ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"]
        cells = []
        for v, k in zip(d + a, keys):
            s_ = sd.get(k)
            z = f"{abs(v) / s_:5.2f}sd" if s_ else "  -  "
            cells.append(f"{k.split('_')[0]} {v:+8.3f} ({z})")
        fx = e.get("intrinsics", {}).get("camera_matrix", [[None]])[0][0] if e.get("intrinsics") else None
        print(f"{e['method']:>9}: " + "  ".join(cells) + (f"  fx {fx:.2f}" if fx else ""))
    tfx = t["cameras"][cam]["camera_matrix"][0][0]
    fx = c["camera_matrix"][0][0]
    print(f"intrinsics fx {fx:.3f} vs true {tfx:.3f}: {100 * (fx - tfx) / tfx:+.3f}%")


main()
