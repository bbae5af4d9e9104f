#!/usr/bin/env python3
"""OpenCV peer of rigcal's chessboard detector (benches/corners.rs runs it).

usage: opencv_detector.py TRUTH_JSON OUT_JSON

For every image listed in TRUTH_JSON (written by `cargo bench --bench corners`, paths relative to its
folder) runs cv2.findChessboardCornersSB with CALIB_CB_ACCURACY (OpenCV's most accurate chessboard
detector), on one thread, and writes per image: found, mean corner error vs the ground-truth `corners_px`
(px; OpenCV's pixel convention is ours: (0, 0) is the centre of the top-left pixel), and the best of
REPEATS timings. OpenCV's corner order is matched to the truth over the grid's symmetries (so the 180°
ambiguity costs it nothing); rigcal's order is scored as returned.

Needs: pip install opencv-python-headless numpy
"""

import json
import os
import sys
import time

import cv2
import numpy as np

REPEATS = 5
# CALIB_CB_NORMALIZE_IMAGE (histogram equalisation) costs SB accuracy (0.2 px mean on the ideal set),
# so OpenCV's best is ACCURACY alone.
FLAGS = cv2.CALIB_CB_ACCURACY


def orderings(corners, cols, rows):
    """The grid read in every way OpenCV might have returned it (row-major cols × rows or rows × cols)."""
    out = []
    for shape in ((rows, cols), (cols, rows)):
        if shape[0] * shape[1] != len(corners):
            continue
        g = corners.reshape(shape[0], shape[1], 2)
        if shape == (cols, rows):
            g = g.transpose(1, 0, 2)
        if g.shape[:2] != (rows, cols):
            continue
        for flip_r in (False, True):
            for flip_c in (False, True):
                h = g[::-1] if flip_r else g
                h = h[:, ::-1] if flip_c else h
                out.append(h.reshape(-1, 2))
    return out


def main():
    truth_path, out_path = sys.argv[1], sys.argv[2]
    base = os.path.dirname(truth_path)
    cv2.setNumThreads(1)
    with open(truth_path) as f:
        truth = json.load(f)
    results = []
    for t in truth:
        img = cv2.imread(os.path.join(base, t["file"]), cv2.IMREAD_GRAYSCALE)
        cols, rows = t["inner_corners"]
        best = float("inf")
        found, corners = False, None
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            found, corners = cv2.findChessboardCornersSB(img, (cols, rows), flags=FLAGS)
            best = min(best, time.perf_counter() - t0)
        err = None
        if found:
            c = corners.reshape(-1, 2).astype(np.float64)
            gt = np.asarray(t["corners_px"], dtype=np.float64)
            err = min(float(np.mean(np.linalg.norm(o - gt, axis=1))) for o in orderings(c, cols, rows))
        results.append({"file": t["file"], "found": bool(found), "mean_err_px": err, "time_s": best})
    with open(out_path, "w") as f:
        json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
