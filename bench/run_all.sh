#!/usr/bin/env bash
# Every benchmark of rigcal against its peer, each printed as a ratio from one run (README, "Performance").
#
#   bash bench/run_all.sh                 # all of them (release build; ~15–25 min on 2 loaded cores)
#   bash bench/run_all.sh lidar corpus    # a subset: lidar camera corners solve e2e memory (corpus = e2e + memory)
#   MEMORY_FRAMES=200 bash bench/run_all.sh memory   # a shorter memory run
#
# Peers: Embree 4 (embreex) for the lidar, the lavapipe fill-rate floor for the camera, OpenCV
# findChessboardCornersSB for the corners (pip-installed here when missing, bench-only), the real rig's sensor
# rates for end to end. Each bench's whole output goes to bench/out/<name>.log; the ratios are gathered at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=bench/out
mkdir -p "$OUT"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
MEMORY_FRAMES="${MEMORY_FRAMES:-1000}"
MEMORY_SPP="${MEMORY_SPP:-1}"

want() {
  local w
  for w in "${SELECTED[@]}"; do [ "$w" = "$1" ] && return 0; done
  return 1
}
SELECTED=("$@")
if [ ${#SELECTED[@]} -eq 0 ]; then SELECTED=(lidar camera corners solve e2e memory); fi
for i in "${!SELECTED[@]}"; do
  if [ "${SELECTED[$i]}" = corpus ]; then SELECTED[$i]=e2e; SELECTED+=(memory); fi
done

py_has() { python3 -c "import $1" >/dev/null 2>&1; }
if want lidar && ! py_has embreex; then pip install -q embreex numpy; fi
if want corners && ! py_has cv2; then pip install -q opencv-python-headless numpy; fi

{
  echo "machine: $(nproc) cores ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')), $(free -g | awk '/Mem:/ {print $2}') GiB"
  echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg)"
  echo "lavapipe: $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || echo '?'); $(rustc --version)"
  echo "rigcal: $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
} | tee "$OUT/machine.txt"

cargo build --release --benches --bin rigcal --quiet

run() { # name, command…
  local name=$1; shift
  echo; echo "=== $name: $*"
  "$@" 2>&1 | tee "$OUT/$name.log"
}

if want corners || want solve; then
  if [ ! -f "$OUT/paper/manifest.json" ]; then
    ./target/release/rigcal generate --scenario paper --seed 0 --quiet --overwrite --out "$OUT/paper"
  fi
fi
want lidar && run lidar python3 bench/embree_lidar.py --repeats 2
want camera && run camera cargo bench --quiet --bench camera
want corners && RIGCAL_BENCH_DATASET="$OUT/paper" run corners cargo bench --quiet --bench corners
want solve && run solve cargo bench --quiet --bench solve -- "$OUT/paper" 3
want e2e && run e2e cargo bench --quiet --bench corpus -- e2e
want memory && run memory cargo bench --quiet --bench corpus -- memory "$MEMORY_FRAMES" "$MEMORY_SPP"

echo; echo "=== summary (ratios; full logs in $OUT/*.log)"
cat "$OUT/machine.txt"
summary() { # name, grep pattern
  [ -f "$OUT/$1.log" ] && want "$1" || return 0
  echo "[$1]"; grep -E "$2" "$OUT/$1.log" | sed 's/^/  /' || true
}
summary lidar 'x Embree|max \|Δt\||Embree +1 thread'
summary camera 'ratio|s/frame'
summary corners 'ratio|^set|^(ideal|ccd|dataset) '
summary solve 'solve|ratio|end to end'
summary e2e 'generate|solve|ratio'
summary memory 'memory:|before generate|ratio'
