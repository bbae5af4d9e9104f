#!/usr/bin/env python3
"""Corner-truth check: OpenCV finds the chessboard's inner corners in rigcal's noise-free camera images and
compares them with the labels (`corners_px`).

    cargo run --example camera_corners -- /tmp/corners      # writes slant_XX.png / slant_XX.json
    pip install opencv-python-headless numpy
    python3 bench/opencv_corners.py /tmp/corners [--max-mean-px 0.05 --max-slant-deg 15]

For every image: `cv2.findChessboardCornersSB(..., CALIB_CB_ACCURACY)`, then `cv2.cornerSubPix` on the SB
result. Both use OpenCV's pixel convention, which is rigcal's: (0, 0) is the centre of the top-left pixel.
Detected corners are matched to labels by nearest neighbour (OpenCV may return the grid in either order).

The peer: OpenCV's own error on a *perfect* image of the same board in the same pose — each pixel the exact
16×16-supersampled box filter of the ideal board, mapped through the homography of the labelled corners,
with the render's grey levels and background — run in the same process. If our pixels or labels were off,
our error would exceed the peer's. Reported per slant, for all corners and for the interior corners (the
outer ring sits half a square from the board's edge, where the white margin meets the background, and is
where OpenCV's own error lives).

Exits non-zero if, for a board within `--max-slant-deg` of facing the camera, the SB mean over interior
corners exceeds `--max-mean-px`, or the mean over all corners exceeds the perfect image's by more than
`--max-excess-px`.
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
PERFECT_SUPERSAMPLING = 16
PERFECT_BORDER_PX = 40


def perfect_image(gray, label, margin_squares):
    """The ideal board through the labels' homography, box-filtered exactly over every pixel (N×N points)."""
    cols, rows = label["grid"]
    truth = np.array(label["corners_px"], dtype=np.float64)
    board = np.array([[i - (cols - 1) / 2, j - (rows - 1) / 2] for j in range(rows) for i in range(cols)])
    h_img_from_board, _ = cv2.findHomography(board, truth)
    board_from_img = np.linalg.inv(h_img_from_board)
    u0, v0 = (truth.min(axis=0) - PERFECT_BORDER_PX).astype(int)
    u1, v1 = (truth.max(axis=0) + PERFECT_BORDER_PX).astype(int)
    h, w = gray.shape
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    # Grey levels from the render: darkest/brightest board pixels, the background just outside the board.
    patch = gray[int(truth[:, 1].min()):int(truth[:, 1].max()), int(truth[:, 0].min()):int(truth[:, 0].max())]
    black, white = float(np.percentile(patch, 2)), float(np.percentile(patch, 98))
    ring = np.concatenate([gray[v0, u0:u1], gray[v1 - 1, u0:u1], gray[v0:v1, u0], gray[v0:v1, u1 - 1]])
    background = float(np.median(ring))
    uu, vv = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
    acc = np.zeros(uu.shape)
    n = PERFECT_SUPERSAMPLING
    half_w, half_h = (cols + 1) / 2, (rows + 1) / 2
    for a in range(n):
        for b in range(n):
            p = np.stack([uu + (a + 0.5) / n - 0.5, vv + (b + 0.5) / n - 0.5, np.ones_like(uu)], -1) @ board_from_img.T
            x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
            squares = (np.abs(x) < half_w) & (np.abs(y) < half_h)
            board_area = (np.abs(x) < half_w + margin_squares) & (np.abs(y) < half_h + margin_squares)
            # The top-left square (column 0, row 0) is black.
            is_black = ((np.floor(x + half_w) + np.floor(y + half_h)) % 2) == 0
            acc += np.where(squares, np.where(is_black, black, white), np.where(board_area, white, background))
    out = gray.copy()
    out[v0:v1, u0:u1] = np.clip(np.round(acc / (n * n)), 0, 255).astype(np.uint8)
    return out


def detect(gray, cols, rows):
    ok, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=cv2.CALIB_CB_ACCURACY)
    if not ok:
        return None, None
    refined = cv2.cornerSubPix(gray, corners.copy(), SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(np.float64), refined.reshape(-1, 2).astype(np.float64)


def errors(detected, truth, cols, rows):
    """Per-label error (row-major grid) of a one-to-one nearest-neighbour match, or None."""
    d = np.linalg.norm(detected[:, None, :] - truth[None, :, :], axis=2)
    nearest = d.argmin(axis=1)
    if len(set(nearest.tolist())) != len(truth):
        return None
    e = np.zeros(len(truth))
    e[nearest] = d[np.arange(len(detected)), nearest]
    return e.reshape(rows, cols)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--max-mean-px", type=float, default=0.05)
    ap.add_argument("--max-slant-deg", type=float, default=15.0)
    ap.add_argument("--max-excess-px", type=float, default=0.01)
    ap.add_argument("--margin-squares", type=float, default=0.5, help="white margin / square size")
    args = ap.parse_args()
    paths = sorted(glob.glob(os.path.join(args.dir, "slant_*.png")))
    if not paths:
        sys.exit(f"no slant_*.png in {args.dir}: run `cargo run --example camera_corners -- {args.dir}` first")
    failed = False
    print("mean corner error, px (interior corners in brackets); 'perfect' = OpenCV on an exact render")
    print(f"{'slant':>6} | {'SB':>16} {'SB+subpix':>16} | {'perfect SB':>16} {'perfect +subpix':>16}")
    for path in paths:
        stem = os.path.splitext(path)[0]
        slant = float(stem.rsplit("_", 1)[1])
        label = json.load(open(stem + ".json"))
        cols, rows = label["grid"]
        truth = np.array(label["corners_px"], dtype=np.float64)
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        ideal = perfect_image(gray, label, args.margin_squares)
        cells = []
        for img in (gray, ideal):
            for det in detect(img, cols, rows):
                e = None if det is None else errors(det, truth, cols, rows)
                cells.append(e)
        if any(e is None for e in cells):
            print(f"{slant:6.0f} | not found or not matching one-to-one: {[e is not None for e in cells]}")
            failed = failed or slant <= args.max_slant_deg
            continue
        fmt = lambda e: f"{e.mean():.4f} ({e[1:-1, 1:-1].mean():.4f})"
        print(f"{slant:6.0f} | {fmt(cells[0]):>16} {fmt(cells[1]):>16} | {fmt(cells[2]):>16} {fmt(cells[3]):>16}")
        if slant <= args.max_slant_deg:
            if cells[0][1:-1, 1:-1].mean() > args.max_mean_px:
                failed = True
            if cells[0].mean() > cells[2].mean() + args.max_excess_px:
                failed = True
    if failed:
        sys.exit(f"FAIL: a board within {args.max_slant_deg}° is off (see the criteria in the docstring)")
    print(
        f"OK: within {args.max_slant_deg}°: interior SB mean ≤ {args.max_mean_px} px and all-corner mean within "
        f"{args.max_excess_px} px of OpenCV's error on the perfect image"
    )


if __name__ == "__main__":
    main()
