#!/usr/bin/env bash
# The basin's corner on existing datasets: every sensor's nominal yaw, roll/pitch and translation off at once.
#
#     bash bench/basin_corners.sh [--bin PATH] [--yaw DEG] [--tilt DEG] [--translation M] --out DIR DATASET...
#
# Each DATASET (a generated dataset with its scans, e.g. from bench/accuracy.sh --keep-scans, named RIG-SEED) gets
# a shadow copy under DIR: its files linked, its manifest's `nominal` rig rewritten so that every sensor's nominal
# yaw is off by ±YAW (default 25°), its roll and pitch by ±TILT each (default 5°) and its x, y, z by ±TRANSLATION
# each (default 0.10 m), the signs drawn per sensor and axis from the dataset's seed — on top of the operator's
# own errors, stated with the operator's σ (the operator does not know). Then `rigcal solve` (joint) and
# `rigcal verify` against the untouched ground truth; `python3 bench/accuracy.py DIR/*-*` tabulates them.
# `rigcal stress --preset basin` sweeps one error at a time on fresh datasets; this is all three at their
# largest, on as many seeds as there are datasets.
set -euo pipefail
BIN=target/release/rigcal
YAW=25
TILT=5
TRANSLATION=0.10
OUT=
while [ $# -gt 0 ]; do
    case "$1" in
        --bin) BIN=$2; shift 2 ;;
        --yaw) YAW=$2; shift 2 ;;
        --tilt) TILT=$2; shift 2 ;;
        --translation) TRANSLATION=$2; shift 2 ;;
        --out) OUT=$2; shift 2 ;;
        -h|--help) sed -n 2,13p "$0"; exit 0 ;;
        *) break ;;
    esac
done
[ -n "$OUT" ] || { echo "basin_corners.sh: --out DIR is required" >&2; exit 2; }
[ $# -gt 0 ] || { echo "basin_corners.sh: no DATASET given" >&2; exit 2; }
[ -x "$BIN" ] || { echo "basin_corners.sh: $BIN not found (cargo build --release, or --bin PATH)" >&2; exit 2; }
mkdir -p "$OUT"
for src in "$@"; do
    src=$(cd "$src" && pwd)
    name=$(basename "$src")
    d="$OUT/$name"
    rm -rf "$d"
    mkdir -p "$d"
    for f in "$src"/*; do
        case "$(basename "$f")" in
            manifest.json|calibration.json|verify) ;;
            *) ln -s "$f" "$d/" ;;
        esac
    done
    python3 - "$src/manifest.json" "$d/manifest.json" "$YAW" "$TILT" "$TRANSLATION" <<'PY'
import json, random, sys
src, dst, yaw, tilt, tr = sys.argv[1], sys.argv[2], *map(float, sys.argv[3:6])
m = json.load(open(src))
rng = random.Random(1000 + int(m["seed"]))
sign = lambda: rng.choice((-1.0, 1.0))
for s in m["nominal"]["sensors"]:
    s["translation_m"] = [v + sign() * tr for v in s["translation_m"]]
    r = s["rotation_deg"]
    s["rotation_deg"] = [r[0] + sign() * tilt, r[1] + sign() * tilt, r[2] + sign() * yaw]
json.dump(m, open(dst, "w"), indent=2)
PY
    # solve exits 3/4 when a sensor is not calibrated / a nominal stands in; verify 1 when a tolerance is missed.
    status=0
    "$BIN" solve "$d" > "$d.solve.log" 2>&1 || status=$?
    echo "$status" > "$d.solve-exit"
    status=0
    "$BIN" verify "$d" > "$d.verify.log" 2>&1 || status=$?
    echo "$status" > "$d.verify-exit"
    echo "$name: solve exit $(cat "$d.solve-exit"), verify exit $status"
done
