#!/usr/bin/env bash
# Fixed slabs vs dynamic slabs on the dam break (experiments/scenes/dam-break.kdl, to t = 0.25 s):
# the fluid runs from the left end of the tank to the right, so slabs cut at the initial
# quantiles end up imbalanced. Runs RANKS ranks on the CPU (one rayon thread each) under
# mpiexec and reports, from timings.csv, the per-step imbalance (max / mean compute time over
# ranks, and max / mean owned particles) and the critical path. A stopgap until `sph exp run`
# launches multi-rank points.
# Usage: experiments/dynamic-balance.sh [OUT=reports/decomposition-balance]   (RANKS="2 4")
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-reports/decomposition-balance}"
RANKS="${RANKS:-2 4}"
SPH="${SPH:-target/release/sph}"
MPIEXEC="${MPIEXEC:-mpiexec.mpich}"
mkdir -p "$OUT/runs"
for dec in slab dynamic; do
  node='decomposition "slab" axis="x"'
  [ "$dec" = dynamic ] && node='decomposition "dynamic" axis="x" interval=20 tolerance=0.05'
  { cat experiments/scenes/dam-break.kdl; echo "$node"; } > "$OUT/runs/$dec.kdl"
  for r in $RANKS; do
    RAYON_NUM_THREADS=1 "$MPIEXEC" -n "$r" "$SPH" run "$OUT/runs/$dec.kdl" --backend cpu --quiet \
      --set output.interval=1 --out "$OUT/runs/$dec-$r" >/dev/null
    rm -f "$OUT/runs/$dec-$r"/frame_*.vtu "$OUT/runs/$dec-$r"/frames.pvd
  done
done
python3 - "$OUT" "$RANKS" <<'PY'
import csv, json, statistics, subprocess, sys, datetime, platform
out, ranks = sys.argv[1], sys.argv[2].split()
commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
phases = ["hash", "sort", "blocks", "density", "force", "integrate"]
lines = [
    "# Fixed vs dynamic slabs on the dam break (CPU)", "",
    f"Machine: {cpu}, {len(open('/proc/cpuinfo').read().split('processor')) - 1} cores; commit {commit}; "
    f"{datetime.date.today()}; command: `experiments/dynamic-balance.sh` (RANKS=\"{' '.join(ranks)}\").", "",
    "Scene: experiments/scenes/dam-break.kdl (3200 particles, to t = 0.25 s) with `decomposition \"slab\" axis=\"x\"`",
    "or `decomposition \"dynamic\" axis=\"x\" interval=20 tolerance=0.05`; one rayon thread per rank.",
    "Imbalance = max / mean over ranks, per step; medians over all steps and over the last quarter",
    "(when the front has crossed the tank). Critical path = sum over steps of the slowest rank's step time.", "",
    "| ranks | decomposition | imbalance (compute time), median | last quarter | imbalance (owned particles), median | last quarter | critical path [s] | wall [s] | migrated | ghosts per rank |",
    "|---|---|---|---|---|---|---|---|---|---|",
]
for r in ranks:
    for dec in ["slab", "dynamic"]:
        d = f"{out}/runs/{dec}-{r}"
        steps = {}
        for row in csv.DictReader(open(f"{d}/timings.csv")):
            steps.setdefault(int(row["step"]), []).append(row)
        v = list(steps.values())
        q = len(v) * 3 // 4
        imb = [float(s[0]["imbalance"]) for s in v]
        own = [max(int(x["owned"]) for x in s) / (sum(int(x["owned"]) for x in s) / len(s)) for s in v]
        crit = sum(max(float(x["total"]) for x in s) for s in v)
        s = json.load(open(f"{d}/summary.json"))
        lines.append(f"| {r} | {dec} | {statistics.median(imb):.3f} | {statistics.median(imb[q:]):.3f} | "
                     f"{statistics.median(own):.3f} | {statistics.median(own[q:]):.3f} | {crit:.2f} | {s['wall_seconds']:.1f} | "
                     f"{s['migrated']} | {s['ghosts']:.0f} |")
open(f"{out}/README.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
