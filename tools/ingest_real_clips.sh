#!/usr/bin/env bash
# Turn the shared real clips (../shared/data/real, or $WILDBENCH_SHARED/data/real) into sequence folders under
# runs/real/ at their native size and frame rate, every frame, for suites/real_clips.toml.  Idempotent: a
# finished ingest is not redone.  7-Scenes is imported without its sensor depth (a monocular benchmark).
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${WILDBENCH_SHARED:-../shared}
REAL="$SHARED/data/real"
OUT=${1:-runs/real}
WB=.venv/bin/wildbench
if [ ! -d "$REAL" ]; then
  echo "ingest_real_clips: $REAL not found (set WILDBENCH_SHARED to the folder holding data/real)" >&2
  exit 2
fi
mkdir -p "$OUT"
video() { # name file fps WxH
  [ -f "$OUT/$1/sequence.json" ] || $WB datasets ingest "$REAL/$2" --fps "$3" --size "$4" --out "$OUT/$1"
}
frames() { # name folder fps WxH
  [ -f "$OUT/$1/sequence.json" ] || $WB datasets ingest "$REAL/$2" --fps "$3" --size "$4" --image-format jpg --out "$OUT/$1"
}
video davis_bear davis_bear/bear.mp4 30 854x480
video davis_paragliding-launch davis_paragliding-launch/paragliding-launch.mp4 30 854x480
video davis_backpack davis_backpack/backpack.mp4 20 368x480
video davis_teddy davis_teddy/teddy.mp4 20 368x480
frames sam2_bedroom sam2_bedroom/frames 24 960x540
frames cut3r_livingroom_001 cut3r_livingroom_001/frames 2 1920x1080
[ -f "$OUT/7scenes_redkitchen_0000_0299/sequence.json" ] || \
  $WB datasets import 7scenes "$REAL/7scenes_redkitchen_0000_0299" --no-depth --out "$OUT/7scenes_redkitchen_0000_0299"
echo "ingest_real_clips: sequences in $OUT"
