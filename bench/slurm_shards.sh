#!/bin/bash
# Runs docs/dataset.md's Slurm array ("Sharding: one corpus over many machines") on this one machine and
# checks that the merged corpus equals the unsharded dataset byte for byte.
#
#   bench/slurm_shards.sh [WORKDIR]     # WORKDIR default: a fresh mktemp -d (kept, printed at the end)
#
# Environment: RIGCAL (default target/release/rigcal), SHARDS (3), SCENARIO (paper), SEED (7).
#
# What it does, each step printed:
#   1. installs Debian's slurm-wlm and munge unless present (apt-get; needs root);
#   2. writes a one-node configuration for this host (/etc/slurm/slurm.conf: one slurmctld, one slurmd,
#      no cgroups: proctrack/linuxproc, task/none) unless one exists, starts munged, slurmctld and slurmd
#      unless running, and waits for the node to be idle;
#   3. writes gen.sbatch exactly as docs/dataset.md shows it and submits it as the array 0…SHARDS−1
#      (`--array` and `--cpus-per-task` on the command line override the file's 0-31 and 8, since this node
#      has 2 CPUs), then the merge with `--dependency=afterok:$jid`, and waits for the merge (`--wait`);
#   4. generates the same dataset unsharded and compares the sha256 of every file of both trees.
# Exit 0 when the trees are identical, 1 when they differ, 2 when Slurm or a job failed.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
RIGCAL=$(realpath "${RIGCAL:-$ROOT/target/release/rigcal}")
SHARDS=${SHARDS:-3}
SCENARIO=${SCENARIO:-paper}
SEED=${SEED:-7}
WORK=${1:-$(mktemp -d /tmp/rigcal-slurm.XXXXXX)}
mkdir -p "$WORK"
WORK=$(realpath "$WORK")
step() { printf '\n== %s\n' "$*"; }
die() { echo "error: $*" >&2; exit 2; }

[ -x "$RIGCAL" ] || die "no rigcal binary at $RIGCAL (cargo build --release, or set RIGCAL)"

step "1. Slurm and munge"
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  apt-get install -y slurm-wlm munge
fi
dpkg-query -W -f '${Package} ${Version}\n' slurmctld slurmd munge

step "2. one-node cluster on $(hostname -s)"
CONF=/etc/slurm/slurm.conf
if [ ! -e "$CONF" ]; then
  # The node line as slurmd measures this machine (CPUs, sockets, cores, memory).
  NODE=$(slurmd -C | head -n 1)
  cat >"$CONF" <<EOF
# Written by rigcal's bench/slurm_shards.sh: one slurmctld and one slurmd on this host.
ClusterName=rigcal
SlurmctldHost=$(hostname -s)(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
$NODE State=UNKNOWN
PartitionName=main Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
  echo "wrote $CONF"
else
  echo "using the existing $CONF"
fi
mkdir -p /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge
chown munge:munge /run/munge 2>/dev/null || true
if [ ! -s /etc/munge/munge.key ]; then
  mungekey --create 2>/dev/null || dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
  chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
fi
pgrep -x munged >/dev/null || su -s /bin/sh munge -c munged || munged --force
munge -n | unmunge >/dev/null || die "munge does not work"
pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
for _ in $(seq 60); do
  state=$(sinfo -h -N -o '%t' 2>/dev/null | head -n 1 || true)
  case "$state" in idle|mix|alloc) break ;; esac
  sleep 1
done
sinfo -N -l
case "$state" in idle|mix|alloc) ;; *) die "node not up (state '$state'; see /var/log/slurm/)" ;; esac

step "3. sbatch array of $SHARDS shards + merge in $WORK"
cd "$WORK"
rm -rf shards corpus unsharded slurm-*.out
mkdir -p shards
mkdir -p bin && ln -sf "$RIGCAL" bin/rigcal
export PATH="$WORK/bin:$PATH"     # sbatch exports the submitting environment (--export=ALL)
# gen.sbatch as docs/dataset.md has it, with the scenario and seed of this run.
cat >gen.sbatch <<EOF
#!/bin/bash
#SBATCH --array=0-31 --cpus-per-task=8
rigcal generate --scenario $SCENARIO --seed $SEED --quiet \\
  --shard "\${SLURM_ARRAY_TASK_ID}/\${SLURM_ARRAY_TASK_COUNT}" --out "shards/\${SLURM_ARRAY_TASK_ID}"
EOF
cat gen.sbatch
start=$(date +%s)
jid=$(sbatch --parsable --array=0-$((SHARDS - 1)) --cpus-per-task=1 gen.sbatch)
echo "array job $jid submitted"
mjid=$(sbatch --parsable --wait --dependency=afterok:$jid --wrap 'rigcal dataset merge shards/* --out corpus') \
  || die "the merge job failed (slurm-*.out in $WORK)"
echo "merge job $mjid done after $(($(date +%s) - start)) s"
sacct_out=$(sacct -j "$jid,$mjid" -o JobID,JobName,State,ExitCode,Elapsed 2>/dev/null || true)
[ -n "$sacct_out" ] && echo "$sacct_out"
squeue
for f in slurm-*.out; do echo "--- $f"; cat "$f"; done
[ -e corpus/manifest.json ] || die "no merged corpus"

step "4. the unsharded run and the byte comparison"
rigcal generate --scenario "$SCENARIO" --seed "$SEED" --quiet --out unsharded
(cd corpus && find . -type f | sort | xargs sha256sum) >corpus.sha256
(cd unsharded && find . -type f | sort | xargs sha256sum) >unsharded.sha256
echo "$(wc -l <corpus.sha256) files in the merged corpus, $(wc -l <unsharded.sha256) in the unsharded dataset"
if cmp -s corpus.sha256 unsharded.sha256; then
  echo "IDENTICAL: every file's sha256 matches ($(sha256sum corpus.sha256 | cut -c1-16) over the list)"
  echo "work directory: $WORK"
else
  diff corpus.sha256 unsharded.sha256 || true
  echo "DIFFERENT (work directory: $WORK)"
  exit 1
fi
