#!/usr/bin/env bash
# Behaviour check for a restructuring: runs every shipped scene (experiments/scenes/*.kdl) for
# STEPS steps on the CPU backend with two sph binaries and compares probes.csv byte for byte
# (the probes are printed with 17 significant digits, so equal files are equal f64 values of
# the f32 state: any change of a formula, an order of summation or a constant shows).
# Usage: scripts/same-probes.sh BEFORE_SPH AFTER_SPH [STEPS]   (default 300 steps)
# Exit 0 when every scene gives identical probes, 1 otherwise (the first differing lines shown).
set -euo pipefail
cd "$(dirname "$0")/.."
before="$1" after="$2" steps="${3:-300}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
status=0
for scene in experiments/scenes/*.kdl; do
  name="$(basename "$scene" .kdl)"
  for side in before after; do
    "${!side}" -q run "$scene" --backend cpu --steps "$steps" --out "$work/$name-$side" \
      >/dev/null 2>"$work/$name-$side.err" || { echo "$name: $side failed:"; cat "$work/$name-$side.err"; status=1; }
  done
  if cmp -s "$work/$name-before/probes.csv" "$work/$name-after/probes.csv"; then
    echo "$name: identical ($(($(wc -l <"$work/$name-after/probes.csv") - 1)) probe rows, $steps steps)"
  else
    echo "$name: DIFFERENT"
    diff "$work/$name-before/probes.csv" "$work/$name-after/probes.csv" | head -6
    status=1
  fi
done
exit $status
