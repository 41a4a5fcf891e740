#!/usr/bin/env bash
# On the GPU machine (see ../shared/device/README.md): the checks and measurements of the
# device-resident halo, in one call. Expects .device/ from
#   ../shared/device/prepare.sh .device target/release/sph <a copy of the cuda_parity test binary named cuda_parity>
# and writes what comes back under $OUT:
#   devices.txt, parity.log                the GPU test suite (ranks sharing the GPU included)
#   <experiment>-<profile>.tgz             reports/<experiment>-<profile>/ from the runner
#   MPS=1: the runs share the GPU through NVIDIA's Multi-Process Service (a control daemon started
#   here, with its pipe and log folders under /tmp, and stopped at the end), and the reports go
#   to REPORTS (default reports; e.g. REPORTS=reports/mps beside the time-sliced ones).
#   KEEP_RUNS=1: the runner keeps every run's folder (per-rank timings.csv), and the tarball has them.
# Usage: SPH_GIT_COMMIT=<commit> experiments/device-halo.sh EXPERIMENT:PROFILE[:SECONDS]...
#   (e.g. strong-scaling:one-gpu weak-scaling:cpu:240 lobovsky:full); PROFILE `full` runs the
#   experiment without a profile (into reports/EXPERIMENT); each experiment runs under its own
#   timeout (SECONDS, else TIMEOUT, default 300), so one that overruns still leaves the others'
#   reports.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-/tmp/out}"
TIMEOUT="${TIMEOUT:-300}"
REPORTS="${REPORTS:-reports}"
mkdir -p "$OUT"
. .device/device-env.sh
if [ "${MPS:-0}" = 1 ]; then
  export CUDA_MPS_PIPE_DIRECTORY=/tmp/sph-mps/pipe CUDA_MPS_LOG_DIRECTORY=/tmp/sph-mps/log
  mkdir -p "$CUDA_MPS_PIPE_DIRECTORY" "$CUDA_MPS_LOG_DIRECTORY"
  nvidia-cuda-mps-control -d || { echo "MPS: nvidia-cuda-mps-control -d failed"; exit 1; }
  trap 'echo quit | nvidia-cuda-mps-control; cp -r "$CUDA_MPS_LOG_DIRECTORY" "$OUT/mps-log"' EXIT
  echo "MPS: control daemon started"
fi
sph devices 2>&1 | tee "$OUT/devices.txt"
if [ "${PARITY:-1}" = 1 ]; then
  # One process per test: a kernel fault is sticky for its CUDA context and would fail every
  # test after it in the same process.
  : >"$OUT/parity.log"
  for t in $(cuda_parity --list 2>/dev/null | sed -n 's/: test$//p'); do
    SPH_REQUIRE_GPU=1 timeout "${PARITY_TIMEOUT:-200}" cuda_parity --exact "$t" --nocapture >>"$OUT/parity.log" 2>&1
    echo "parity $t: exit $?"
  done
  echo "parity: $(grep -c '^test result: ok' "$OUT/parity.log") passed, $(grep -c '^test result: FAILED' "$OUT/parity.log") failed"
fi
for job in "$@"; do
  exp="${job%%:*}"
  rest="${job#*:}"
  profile="${rest%%:*}"
  limit="$TIMEOUT"
  [ "$rest" != "$profile" ] && limit="${rest#*:}"
  if [ "$profile" = full ]; then
    selected=() report="$REPORTS/$exp"
  else
    selected=(--profile "$profile") report="$REPORTS/$exp-$profile"
  fi
  keep=()
  [ "${KEEP_RUNS:-0}" = 1 ] && keep=(--keep-runs)
  timeout "$limit" sph exp run "experiments/$exp.kdl" "${selected[@]}" "${keep[@]}" --force --out "$REPORTS" --mpiexec .device/mpirun \
    >"$OUT/$exp-$profile.log" 2>&1
  echo "$exp $profile: exit $?"
  tail -3 "$OUT/$exp-$profile.log"
  # Cut short by the timeout: the report of the runs that finished.
  [ -f "$report/results.parquet" ] && sph report "$report" >/dev/null 2>&1
  tar czf "$OUT/$exp-$profile.tgz" --exclude "*.vtu" "$report" "$OUT/$exp-$profile.log" 2>/dev/null
done
