#!/usr/bin/env bash
# The accuracy table of the README: generate → solve → verify every rig on seeds, the default operator model.
#
#   bash bench/accuracy.sh [--seeds "0 1 2"] [--rigs "paper bumper roof wide"] [--out DIR] [--keep-scans]
#                          [--bin PATH]
#
# Release build. Each dataset is DIR/RIG-SEED (default DIR bench/out/accuracy); its scans are removed once it is
# verified unless --keep-scans (a 400-scan dataset is ≈ 0.4 GB). Prints the table of bench/accuracy.py. Takes
# ≈ 2–3 min per dataset on 2 free cores. `--bin PATH` runs that rigcal binary instead of building this tree's
# (a fixed binary for a long run while the tree changes, or two builds compared on the same seeds).
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS="0 1 2 3 4 5 6 7 8 9"
RIGS="paper bumper roof wide"
OUT=bench/out/accuracy
KEEP=0
BIN=
while [ $# -gt 0 ]; do
  case "$1" in
    --seeds) SEEDS="$2"; shift 2 ;;
    --rigs) RIGS="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --keep-scans) KEEP=1; shift ;;
    --bin) BIN="$2"; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
if [ -z "$BIN" ]; then
  cargo build --release --locked --bin rigcal
  BIN=target/release/rigcal
fi
mkdir -p "$OUT"
for rig in $RIGS; do
  for seed in $SEEDS; do
    d="$OUT/$rig-$seed"
    "$BIN" generate --quiet --scenario "$rig" --seed "$seed" --out "$d" --overwrite
    # solve exits 3 when a sensor is not calibrated; verify 1 when a tolerance is missed: both are results here.
    "$BIN" solve "$d" > "$d.solve.log" 2>&1 || echo "$rig-$seed: solve exited $?" >&2
    status=0
    "$BIN" verify "$d" > "$d.verify.log" 2>&1 || status=$?
    echo "$status" > "$d.verify-exit"
    if [ "$KEEP" = 0 ]; then find "$d/frames" -name '*.pcd' -delete; fi
  done
done
dirs=()
for rig in $RIGS; do for seed in $SEEDS; do dirs+=("$OUT/$rig-$seed"); done; done
python3 bench/accuracy.py "${dirs[@]}"
