#!/usr/bin/env bash
# On the GPU machine (see ../shared/device/README.md, and experiments/device-halo.sh for the
# bundle): issue 17's soak. The dam break for STEPS steps (default 100000) on RANKS ranks
# (default 4) sharing the GPU, dynamic decomposition, with every particle's ownership checked at
# each migration (SPH_CHECK_OWNERSHIP=1) and, every SAMPLE seconds, the GPU memory of each rank
# (nvidia-smi) and its host memory (VmRSS), so that a leak shows as a rising line. Writes
# reports/soak/ (summary.json, memory.csv, README.md with the card, commit, command,
# date and the checks) and $OUT/soak.tgz of it.
# Usage: SPH_GIT_COMMIT=<commit> experiments/soak.sh [--backend cpu for a try without a GPU]
# Env: STEPS, RANKS, SAMPLE, MPIRUN (default .device/mpirun), SCENE.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-/tmp/out}"
STEPS="${STEPS:-100000}" RANKS="${RANKS:-4}" SAMPLE="${SAMPLE:-5}"
SCENE="${SCENE:-experiments/scenes/dam-break.kdl}"
MPIRUN="${MPIRUN:-.device/mpirun}"
backend=(--backend cuda)
[ "${1:-}" = --backend ] && backend=(--backend "$2")
mkdir -p "$OUT"
[ -f .device/device-env.sh ] && . .device/device-env.sh
dir=reports/soak
run=runs/soak
rm -rf "$dir" "$run"
mkdir -p "$dir"
# Frames every simulated second only (the soak is about the steps), the decomposition
# rebalanced every 50 steps when the imbalance exceeds 10 %.
cmd=(sph run "$SCENE" "${backend[@]}" --steps "$STEPS" --out "$run" --force
  --set time.end=1000 --set output.interval=1 --set decomposition=dynamic)
SPH_CHECK_OWNERSHIP=1 "$MPIRUN" -n "$RANKS" "${cmd[@]}" >"$OUT/soak.log" 2>&1 &
launcher=$!
echo "seconds,pid,gpu_mib,rss_kib" >"$dir/memory.csv"
start=$SECONDS
while kill -0 "$launcher" 2>/dev/null; do
  sleep "$SAMPLE"
  t=$((SECONDS - start))
  declare -A gpu=()
  if command -v nvidia-smi >/dev/null 2>&1; then
    while IFS=', ' read -r pid mib; do
      [ -n "$pid" ] && gpu[$pid]=$mib
    done < <(nvidia-smi --query-compute-apps=pid,used_memory --format=csv,noheader,nounits 2>/dev/null)
  fi
  for pid in $(pgrep -x sph); do
    rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null)
    [ -n "$rss" ] && echo "$t,$pid,${gpu[$pid]:-},$rss" >>"$dir/memory.csv"
  done
  unset gpu
done
wait "$launcher"
rc=$?
echo "soak: exit $rc after $((SECONDS - start)) s"
tail -3 "$OUT/soak.log"
cp "$run/summary.json" "$dir/" 2>/dev/null
# First and last minute's memory per rank: a flat line has the same figures at both ends.
memory=$(awk -F, 'NR > 1 { if (!($2 in first)) { first[$2] = $0 } last[$2] = $0 }
  END { for (p in first) print "| " p " | " first[p] " | " last[p] " |" }' "$dir/memory.csv")
device=$( (sph devices 2>&1 || true) | head -1)
checks=$(python3 - "$dir/summary.json" <<'EOF' 2>&1
import json, sys
s = json.load(open(sys.argv[1]))
keys = ["status", "steps", "sim_time", "wall_seconds", "particle_updates_per_second", "ranks",
        "particles", "lost_particles", "leaked_particles", "wall_penetration", "ownership_checks",
        "migrated", "imbalance", "max_density_error", "device"]
for k in keys:
    if k in s:
        print(f"| {k} | {s[k]} |")
EOF
)
{
  echo "# Soak: $STEPS steps on $RANKS ranks sharing one GPU"
  echo
  echo "$(date -u +%Y-%m-%d), commit ${SPH_GIT_COMMIT:-unknown}, $device. Written by"
  echo "experiments/soak.sh (issue 17): \`SPH_CHECK_OWNERSHIP=1 mpirun -n $RANKS ${cmd[*]}\`,"
  echo "exit $rc. Every particle id on exactly one rank was checked after each migration"
  echo "(SPH_CHECK_OWNERSHIP=1; the run stops at the first failure)."
  echo
  echo "| summary.json | value |"
  echo "|---|---|"
  echo "$checks"
  echo
  echo "Memory of each rank every $SAMPLE s (memory.csv: seconds, pid, GPU MiB from nvidia-smi,"
  echo "host VmRSS KiB), the first and the last sample:"
  echo
  echo "| pid | first (s, pid, GPU MiB, RSS KiB) | last |"
  echo "|---|---|---|"
  echo "$memory"
} >"$dir/README.md"
tar czf "$OUT/soak.tgz" "$dir" "$OUT/soak.log" 2>/dev/null
exit "$rc"
