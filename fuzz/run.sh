#!/usr/bin/env bash
# Runs every fuzz target (or those named) and prints one table row each: how long, how many cases, the
# coverage reached. A target stops at 10⁶ cases or after SECONDS_PER_TARGET (default 600) seconds, whichever
# comes first; any crash, a case over 10 s (-timeout) or an RSS over 1 GiB fails it, and libFuzzer writes
# the input to fuzz/artifacts/<target>/ (turn it into a tests/corpus/ case, docs/fuzzing.md).
# Needs: rustup's nightly toolchain and `cargo install cargo-fuzz`.
set -euo pipefail
cd "$(dirname "$0")"
limit=${SECONDS_PER_TARGET:-600}
runs=${RUNS_PER_TARGET:-1000000}
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=(pcd glb scenario manifest capture_log calibration solver)
fi
[ -d corpus ] || ./seed.sh >/dev/null
cargo +nightly fuzz build -s none >/dev/null
echo "| target | seconds | cases | cases/s | coverage | result |"
echo "|---|---|---|---|---|---|"
status=0
for t in "${targets[@]}"; do
  log=$(mktemp)
  start=$(date +%s)
  rc=0
  cargo +nightly fuzz run -s none "$t" -- -runs="$runs" -max_total_time="$limit" -timeout=10 \
    -rss_limit_mb=1024 -print_final_stats=1 >"$log" 2>&1 || rc=$?
  # libFuzzer's own clock (the build before it is not counted); the wall clock if it died before saying.
  secs=$(grep -oE 'Done [0-9]+ runs in [0-9]+ second' "$log" | grep -oE 'in [0-9]+' | grep -oE '[0-9]+' || true)
  [ -n "$secs" ] || secs=$(( $(date +%s) - start ))
  cases=$(grep -oE 'stat::number_of_executed_units: *[0-9]+' "$log" | grep -oE '[0-9]+$' || echo "?")
  cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -1 | grep -oE '[0-9]+' || echo "?")
  rate=$(awk -v c="$cases" -v s="$secs" 'BEGIN { if (s > 0 && c ~ /^[0-9]+$/) printf "%d", c / s; else print "?" }')
  if [ "$rc" -eq 0 ]; then result=ok; else result="FAILED (rc $rc, log $log)"; status=1; fi
  echo "| $t | $secs | $cases | $rate | $cov | $result |"
  [ "$rc" -eq 0 ] && rm -f "$log"
done
exit "$status"
