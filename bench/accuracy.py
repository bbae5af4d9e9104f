#!/usr/bin/env python3
"""Summarise `rigcal verify` reports of many rigs and seeds as the accuracy table of the README.

    python3 bench/accuracy.py DIR...      # each DIR a solved and verified dataset, named RIG-SEED

Per dataset one line; per rig the range over its seeds and how many seeds meet each tolerance. The columns are
the worst pair's relative rotation and translation, the worst sensor height error, the worst lidar-to-camera
overlay, the ground-truth corner reprojection with the gauge removed, the worst absolute error over its stated
1σ (x, y, roll, pitch, yaw: verify judges a height by its tolerance alone), and verify's verdict (its exit code,
0 = every tolerance met).
"""
import json
import os
import re
import sys
from collections import defaultdict

COLUMNS = [
    # (title, key, tolerance key in report["tolerances"] or a number, format)
    ("rel. rotation °", "relrot", 0.02, "{:.4f}"),
    ("rel. translation mm", "reltr", 3.0, "{:.2f}"),
    ("heights mm", "height", 3.0, "{:.2f}"),
    ("overlay px", "overlay", 0.2, "{:.3f}"),
    ("corners px", "corners", 0.1, "{:.3f}"),
    ("|abs|/σ", "abs_z", 3.0, "{:.2f}"),
]


def row(d):
    r = json.load(open(os.path.join(d, "verify", "report.json")))
    pairs = r.get("pairs") or []
    sensors = r.get("sensors") or []
    l2c = r.get("lidar_to_camera") or {}
    out = {
        "relrot": max((p["rotation_error_total_deg"] for p in pairs), default=float("nan")),
        "reltr": 1e3 * max((p["translation_error_norm_m"] for p in pairs), default=float("nan")),
        "height": 1e3 * max((abs(s["translation_error_xyz_m"][2]) for s in sensors), default=float("nan")),
        "overlay": max((v["rms_px"] for v in l2c.values()), default=float("nan")),
        "corners": (r.get("reprojection") or {}).get("rms_px", float("nan")),
        # normalised is [x, y, z, roll, pitch, yaw]; verify's SIGMA_JUDGED_AXES leave z (the height) out.
        "abs_z": max(
            (abs(z) for s in sensors for k, z in enumerate(s.get("normalised", [])) if k != 2),
            default=float("nan"),
        ),
    }
    # bench/accuracy.sh writes verify's exit status beside the dataset, not into it.
    status_file = os.path.normpath(d) + ".verify-exit"
    out["verify"] = open(status_file).read().strip() if os.path.exists(status_file) else "?"
    return out


def main(dirs):
    by_rig = defaultdict(list)
    for d in dirs:
        name = os.path.basename(os.path.normpath(d))
        m = re.match(r"(.+)-(\d+)$", name)
        rig, seed = (m.group(1), int(m.group(2))) if m else (name, 0)
        try:
            by_rig[rig].append((seed, row(d)))
        except (OSError, KeyError, ValueError) as e:
            print(f"{name}: no usable verify report ({e})", file=sys.stderr)
    head = "| rig | " + " | ".join(f"{t} ≤ {tol:g}" for t, _, tol, _ in COLUMNS) + " | verify PASS |"
    print(head)
    print("|" + "---|" * (len(COLUMNS) + 2))
    for rig, rows in sorted(by_rig.items()):
        rows.sort()
        cells = []
        for _, key, tol, fmt in COLUMNS:
            vals = [r[key] for _, r in rows]
            ok = sum(1 for v in vals if v <= tol)
            cells.append(f"{fmt.format(min(vals))}–{fmt.format(max(vals))} ({ok}/{len(vals)})")
        passed = sum(1 for _, r in rows if r["verify"] == "0")
        seeds = ",".join(str(s) for s, _ in rows)
        print(f"| {rig} (seeds {seeds}) | " + " | ".join(cells) + f" | {passed}/{len(rows)} |")
    print()
    for rig, rows in sorted(by_rig.items()):
        for seed, r in rows:
            vals = " ".join(f"{key}={fmt.format(r[key])}" for _, key, _, fmt in COLUMNS)
            print(f"{rig}-{seed}: {vals} verify_exit={r['verify']}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
