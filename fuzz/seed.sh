#!/usr/bin/env bash
# Fills fuzz/corpus/<target>/ with the seeds each target starts from: the malformed files of tests/corpus/, the
# example recording's files (datasets/real-paper), the bundled scenarios and target models, and small valid
# PCDs cut from the example's scans. Rerunning it adds nothing twice (file names are content hashes).
set -euo pipefail
cd "$(dirname "$0")"
root=..
put() { # target file
  mkdir -p "corpus/$1"
  cp "$2" "corpus/$1/$(sha1sum "$2" | cut -c1-16)"
}
for f in "$root"/tests/corpus/pcd/*.pcd; do put pcd "$f"; done
for f in "$root"/tests/corpus/gltf/*.gltf "$root"/assets/targets/*.glb; do put glb "$f"; done
for f in "$root"/assets/scenarios/*.toml; do put scenario "$f"; done
put manifest "$root/datasets/real-paper/manifest.json"
put capture_log "$root/datasets/real-paper/capture_log.json"
mkdir -p corpus/solver && head -c 64 /dev/zero > corpus/solver/zeros
# Small valid PCDs: the first 40 points of one example scan, binary and ascii.
python3 - "$root/datasets/real-paper/frames/000000/lidar_left.pcd" <<'PY'
import re, struct, sys, os
data = open(sys.argv[1], 'rb').read()
head, body = data.split(b"DATA binary\n", 1)
n = 40
head = re.sub(rb"WIDTH \d+", b"WIDTH %d" % n, head)
head = re.sub(rb"POINTS \d+", b"POINTS %d" % n, head)
os.makedirs("corpus/pcd", exist_ok=True)
open("corpus/pcd/cut-binary", "wb").write(head + b"DATA binary\n" + body[:34 * n])
rows = []
for i in range(n):
    r = body[34 * i:34 * (i + 1)]
    x, y, z, it, layer, echo, beam, scan, az, el, rg = struct.unpack("<ffffBBHHfff", r)
    rows.append(b"%g %g %g %g %d %d %d %d %g %g %g" % (x, y, z, it, layer, echo, beam, scan, az, el, rg))
open("corpus/pcd/cut-ascii", "wb").write(head + b"DATA ascii\n" + b"\n".join(rows) + b"\n")
PY
# A calibration of the example: solve it once (needs the built rigcal).
bin=
for b in "$root/target/release/rigcal" "$root/target/debug/rigcal"; do
  if [ -z "$bin" ] && [ -x "$b" ]; then bin=$b; fi
done
if [ -n "$bin" ]; then
  tmp=$(mktemp -d)
  cp -r "$root/datasets/real-paper" "$tmp/ds"
  "$bin" solve "$tmp/ds" >/dev/null 2>&1 || true
  [ -f "$tmp/ds/calibration.json" ] && put calibration "$tmp/ds/calibration.json"
  rm -rf "$tmp"
fi
ls corpus | while read -r t; do echo "$t: $(ls "corpus/$t" | wc -l) seeds"; done
