#!/usr/bin/env bash
# Starts a one-node Slurm cluster on this machine from Debian's packages (docs/sources.md §8), for the sweep's
# end-to-end test and for trying `coordigraph sweep --backend slurm` by hand. Everything it writes (slurm.conf,
# state, spool, logs, pid files) goes into STATE_DIR; stop it with scripts/slurm/stop-local.sh STATE_DIR.
#
#   scripts/slurm/start-local.sh STATE_DIR [SLURMCTLD_PORT SLURMD_PORT]
#   export SLURM_CONF=STATE_DIR/slurm.conf    # then sbatch, squeue, sinfo, sacct talk to this cluster
#
# Needs root (the daemons run as root; missing packages are installed with apt-get). Exits non-zero with a
# message saying what is missing or which daemon failed (its log is printed).
set -euo pipefail

if [ $# -lt 1 ]; then
    echo "usage: $0 STATE_DIR [SLURMCTLD_PORT SLURMD_PORT]" >&2
    exit 2
fi
state_dir=$(mkdir -p "$1" && cd "$1" && pwd)
ctld_port=${2:-6817}
slurmd_port=${3:-6818}

if [ "$(id -u)" -ne 0 ]; then
    echo "start-local.sh: a local Slurm cluster needs root (its daemons run as root); run as root or skip the Slurm test" >&2
    exit 1
fi

packages=(slurmctld slurmd slurm-client munge)
missing=()
for package in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "start-local.sh: installing ${missing[*]}" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# munge: the package makes its key; start the daemon unless one is already serving.
if ! munge -n </dev/null >/dev/null 2>&1; then
    mkdir -p /run/munge
    chown munge:munge /run/munge 2>/dev/null || true
    munged --force 2>"$state_dir/munged.err" || {
        echo "start-local.sh: munged did not start:" >&2
        cat "$state_dir/munged.err" >&2
        exit 1
    }
    # Remember that we started it, so stop-local.sh stops it again.
    cp /run/munge/munged.pid "$state_dir/munged.pid" 2>/dev/null || pgrep -n -x munged >"$state_dir/munged.pid"
    for _ in $(seq 50); do munge -n </dev/null >/dev/null 2>&1 && break; sleep 0.1; done
fi

host=$(hostname -s)
cpus=$(nproc)
mkdir -p "$state_dir/state" "$state_dir/spool"
cat >"$state_dir/slurm.conf" <<CONF
ClusterName=local
SlurmctldHost=$host
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$state_dir/state
SlurmdSpoolDir=$state_dir/spool
SlurmctldPidFile=$state_dir/slurmctld.pid
SlurmdPidFile=$state_dir/slurmd.pid
SlurmctldLogFile=$state_dir/slurmctld.log
SlurmdLogFile=$state_dir/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
NodeName=$host CPUs=$cpus RealMemory=20000 State=UNKNOWN
PartitionName=main Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$state_dir/slurm.conf"

fail() {
    echo "start-local.sh: $1" >&2
    for log in slurmctld.log slurmd.log; do
        [ -f "$state_dir/$log" ] && { echo "--- $log" >&2; tail -20 "$state_dir/$log" >&2; }
    done
    exit 1
}

slurmctld -c -f "$SLURM_CONF" || fail "slurmctld did not start"
slurmd -f "$SLURM_CONF" || fail "slurmd did not start"
for _ in $(seq 120); do
    if sinfo -h -o '%T' 2>/dev/null | grep -qx idle; then
        echo "start-local.sh: cluster up (node $host, $cpus CPUs); export SLURM_CONF=$SLURM_CONF"
        exit 0
    fi
    sleep 0.5
done
fail "the node did not become idle within 60 s (sinfo: $(sinfo -h 2>&1 | head -3))"
