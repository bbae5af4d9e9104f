#!/usr/bin/env python3
"""Corner-truth check: OpenCV finds the chessboard's inner corners in rigcal's noise-free camera images and
compares them with the labels (`corners_px`).

    cargo run --example camera_corners -- /tmp/corners      # writes slant_XX.png / slant_XX.json
    pip install opencv-python-headless numpy
    python3 bench/opencv_corners.py /tmp/corners [--max-mean-px 0.05 --max-slant-deg 15]

For every image: `cv2.findChessboardCornersSB(..., CALIB_CB_ACCURACY)`, then `cv2.cornerSubPix` on the SB
result. Both use OpenCV's pixel convention, which is rigcal's: (0, 0) is the centre of the top-left pixel.
Detected corners are matched to labels by nearest neighbour (OpenCV may return the grid in either order).
Exits non-zero if any board within `--max-slant-deg` of facing the camera has a mean error above
`--max-mean-px` (the target of issue 3: 0.05 px within 15°).
"""

import argparse
import glob
import json
import os
import sys

import cv2
import numpy as np

SUBPIX_WINDOW = (5, 5)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-5)


def match(detected, truth):
    """Mean/max distance between detected corners and their nearest labels (one-to-one check)."""
    d = np.linalg.norm(detected[:, None, :] - truth[None, :, :], axis=2)
    nearest = d.argmin(axis=1)
    if len(set(nearest.tolist())) != len(truth):
        return None
    err = d[np.arange(len(detected)), nearest]
    return err.mean(), err.max(), (detected - truth[nearest]).mean(axis=0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--max-mean-px", type=float, default=0.05)
    ap.add_argument("--max-slant-deg", type=float, default=15.0)
    args = ap.parse_args()
    paths = sorted(glob.glob(os.path.join(args.dir, "slant_*.png")))
    if not paths:
        sys.exit(f"no slant_*.png in {args.dir}: run `cargo run --example camera_corners -- {args.dir}` first")
    failed = False
    print(f"{'slant':>6} {'SB mean':>9} {'SB max':>8} {'+subpix mean':>13} {'+subpix max':>12}  bias(u,v) px")
    for path in paths:
        stem = os.path.splitext(path)[0]
        slant = float(stem.rsplit("_", 1)[1])
        label = json.load(open(stem + ".json"))
        cols, rows = label["grid"]
        truth = np.array([c for c in label["corners_px"]], dtype=np.float64)
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        ok, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=cv2.CALIB_CB_ACCURACY)
        if not ok:
            print(f"{slant:6.0f}  not found")
            failed = failed or slant <= args.max_slant_deg
            continue
        sb = corners.reshape(-1, 2).astype(np.float64)
        refined = cv2.cornerSubPix(gray, corners.copy(), SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
        sub = refined.reshape(-1, 2).astype(np.float64)
        m_sb, m_sub = match(sb, truth), match(sub, truth)
        if m_sb is None or m_sub is None:
            print(f"{slant:6.0f}  corners do not match the labels one-to-one")
            failed = True
            continue
        print(
            f"{slant:6.0f} {m_sb[0]:9.4f} {m_sb[1]:8.4f} {m_sub[0]:13.4f} {m_sub[1]:12.4f}"
            f"  ({m_sub[2][0]:+.4f}, {m_sub[2][1]:+.4f})"
        )
        if slant <= args.max_slant_deg and min(m_sb[0], m_sub[0]) > args.max_mean_px:
            failed = True
    if failed:
        sys.exit(f"FAIL: a board within {args.max_slant_deg}° has mean error > {args.max_mean_px} px")
    print(f"OK: every board within {args.max_slant_deg}° is within {args.max_mean_px} px mean")


if __name__ == "__main__":
    main()
