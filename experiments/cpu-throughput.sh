#!/usr/bin/env bash
# CPU throughput of the seed report's setting (experiments/scenes/seed-box.kdl: r = 1.74 s,
# Müller 2003 kernels, linear EOS, viscosity, gravity, a resting block in a tank) at 100k and 1M
# particles: REPEATS runs of STEPS steps each; the table quotes the median particle-updates per
# second. A stopgap until `sph exp run` (the experiment runner) exists.
# Usage: experiments/cpu-throughput.sh [OUT=reports/cpu-throughput]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-reports/cpu-throughput}"
REPEATS="${REPEATS:-3}"
STEPS="${STEPS:-10}"
SPH="${SPH:-target/release/sph}"
mkdir -p "$OUT"
declare -A SIZE=([100k]="1,1,0.1 1,1,0.5" [1M]="1,1,1 1,1,1.5")
for n in 100k 1M; do
  read -r block tank <<<"${SIZE[$n]}"
  for r in $(seq 1 "$REPEATS"); do
    "$SPH" run experiments/scenes/seed-box.kdl --backend cpu --quiet --steps "$STEPS" \
      --set "block.max=$block" --set "boundary.tank.max=$tank" --out "$OUT/runs/$n-$r" >/dev/null
  done
done
python3 - "$OUT" "$REPEATS" "$STEPS" <<'PY'
import json, statistics, subprocess, sys, datetime, platform
out, repeats, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
rows = []
for n in ["100k", "1M"]:
    runs = [json.load(open(f"{out}/runs/{n}-{r}/summary.json")) for r in range(1, repeats + 1)]
    pups = [s["particle_updates_per_second"] for s in runs]
    med = lambda key: statistics.median(s["phase_median"][key] for s in runs) * 1e3
    rows.append((n, runs[0]["particles"], runs[0]["mean_neighbours"], statistics.median(pups), min(pups), max(pups),
                 *(med(k) for k in ["hash", "sort", "blocks", "density", "force", "integrate"])))
with open(f"{out}/README.md", "w") as f:
    f.write("# CPU throughput, seed report setting (r = 1.74 s)\n\n")
    f.write(f"Machine: {cpu}, {runs[0]['device']}. Commit {commit}, {datetime.date.today()}.\n")
    f.write(f"Command: `experiments/cpu-throughput.sh` ({repeats} runs x {steps} steps per size; medians).\n\n")
    f.write("| particles | neighbours | particle-updates/s (median) | min | max | hash ms | sort ms | blocks ms | density ms | force ms | integrate ms |\n")
    f.write("|---|---|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        f.write(f"| {r[1]} | {r[2]:.1f} | {r[3]:.3e} | {r[4]:.3e} | {r[5]:.3e} | " + " | ".join(f"{x:.2f}" for x in r[6:]) + " |\n")
print(open(f"{out}/README.md").read())
PY
