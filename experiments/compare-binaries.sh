#!/usr/bin/env bash
# CPU results of two sph binaries on the shipped scenes (issue 14: a restructuring leaves them
# bit-identical): each scene run REPEATS times (default 3) by each binary, on the CPU with this
# machine's threads; probes.csv of the two binaries compared byte for byte, and the wall time of
# the runs (median). Prints a Markdown table; the runs stay in OUT.
# Usage: experiments/compare-binaries.sh OLD_SPH NEW_SPH [OUT], REPEATS=N from the environment.
set -euo pipefail
cd "$(dirname "$0")/.."
old=$1 new=$2 out=${3:-/tmp/compare-binaries}
repeats=${REPEATS:-3}
# Each case: its name, the scene file and the extra arguments, separated by bars.
cases=(
  "dam-break|experiments/scenes/dam-break.kdl|"
  "lobovsky (Adami walls)|experiments/scenes/lobovsky.kdl|--steps 300"
  "lobovsky delta-SPH|experiments/scenes/lobovsky.kdl|--steps 300 --set effects.density-diffusion.delta=0.1"
  "poiseuille|experiments/scenes/poiseuille.kdl|--steps 300"
  "collision|experiments/scenes/collision.kdl|--steps 300"
  "hydrostatic|experiments/scenes/hydrostatic.kdl|--steps 300"
  "drop|experiments/scenes/drop.kdl|--steps 300"
)
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
wall() { sed -n 's/.*"wall_seconds": *\([0-9.e+-]*\).*/\1/p' "$1/summary.json"; }
echo "| scene | probes.csv old vs new | repeats identical | old wall s (median of $repeats) | new wall s |"
echo "|---|---|---|---|---|"
for c in "${cases[@]}"; do
  IFS='|' read -r name scene args <<<"$c"
  key=$(echo "$name" | tr -c 'a-zA-Z0-9\n' '-')
  for bin in old new; do
    for r in $(seq 1 "$repeats"); do
      # shellcheck disable=SC2086
      "${!bin}" run "$scene" --backend cpu --out "$out/$key-$bin-$r" --force --quiet $args
    done
  done
  same=$(cmp -s "$out/$key-old-1/probes.csv" "$out/$key-new-1/probes.csv" && echo identical || echo DIFFERENT)
  repeat=yes
  for r in $(seq 2 "$repeats"); do
    for bin in old new; do
      cmp -s "$out/$key-$bin-1/probes.csv" "$out/$key-$bin-$r/probes.csv" || repeat=no
    done
  done
  t_old=$(for r in $(seq 1 "$repeats"); do wall "$out/$key-old-$r"; done | median)
  t_new=$(for r in $(seq 1 "$repeats"); do wall "$out/$key-new-$r"; done | median)
  echo "| $name | $same | $repeat | $t_old | $t_new |"
done
