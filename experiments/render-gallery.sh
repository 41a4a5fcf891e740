#!/usr/bin/env bash
# On the GPU machine (see ../shared/device/README.md, and experiments/device-halo.sh for the
# bundle): the README's gallery, ray traced at 1920 x 1080 on the GPU during `sph run` (the run
# renders on the device it simulates on). Writes reports/render-gallery/ (the kept images, each
# run's summary.json with what its images cost, README.md with the card, commit, date and
# commands) and $OUT/render-gallery.tgz of it.
# Usage: SPH_GIT_COMMIT=<commit> experiments/render-gallery.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-/tmp/out}"
mkdir -p "$OUT"
. .device/device-env.sh
dir=reports/render-gallery
rm -rf "$dir" runs/gallery
mkdir -p "$dir"
device=$(sph devices 2>&1 | head -1)
{
  echo "# Rendered on the GPU: the gallery"
  echo
  echo "$(date -u +%Y-%m-%d), commit ${SPH_GIT_COMMIT:-unknown}, $device; each image ray traced"
  echo "(depth 3, 1920 x 1080) by kernels/render.cu during \`sph run --backend cuda\`. Written by"
  echo "experiments/render-gallery.sh; each run's summary.json here has its images' cost (\`render\`)."
  echo
  echo "| image | command | simulated time |"
  echo "|---|---|---|"
} >"$dir/README.md"
# NAME KEEP (image indices) SCENE [--set ...]
gallery() {
  local name=$1 keep=$2 scene=$3
  shift 3
  local cmd=(sph run "$scene" --backend cuda --out "runs/gallery/$name" --force "$@")
  timeout "${LIMIT:-240}" "${cmd[@]}" >"$OUT/$name.log" 2>&1
  echo "$name: exit $?"
  tail -2 "$OUT/$name.log"
  cp "runs/gallery/$name/summary.json" "$dir/$name-summary.json" 2>/dev/null
  for k in $keep; do
    local png
    png=$(printf "runs/gallery/%s/render_%05d.png" "$name" "$k")
    [ -f "$png" ] || continue
    cp "$png" "$dir/$name-$k.png"
    echo "| [$name-$k.png]($name-$k.png) | \`${cmd[*]}\` | image $k |" >>"$dir/README.md"
  done
}
# The shipped dam break has no render node: these settings make one, the camera closer than
# the default one, which frames the whole tank, 0.4 a wide and 6 a long.
gallery dam-break "3 6" experiments/scenes/dam-break.kdl \
  --set render.size=1920,1080 --set output.render-interval=0.04 \
  --set render.camera.eye=0.17,-0.28,0.13 --set render.camera.target=0.17,0.011,0.03
gallery collision "2 5" experiments/scenes/collision.kdl \
  --set render.size=1920,1080 --set output.render-interval=0.005
gallery dam-break-box "5 8" experiments/scenes/dam-break-box.kdl
tar czf "$OUT/render-gallery.tgz" "$dir"
