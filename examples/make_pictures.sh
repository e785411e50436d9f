#!/usr/bin/env bash
# Regenerate the README pictures of detect / bake / light / relight / composite.
# CKPT defaults to the shipped weights; without trained weights pass any checkpoint
# (e.g. an untrained `small` one) and expect poor-looking results.
set -euo pipefail
cd "$(dirname "$0")/.."
PH=${PH:-.venv/bin/phorhum}
OUT=${OUT:-examples/pictures}
CK=${CKPT:+--checkpoint $CKPT}
CKR=${CKPT:+-c $CKPT}
RES=${RES:-256}
mkdir -p "$OUT"
$PH detect examples/pifu_ryota.png -o "$OUT/detect" --overwrite
$PH detect examples/skimage_astronaut.png -o "$OUT/detect" --matte --overwrite
$PH reconstruct examples/pifu_ryota.png -o "$OUT/results" -r "$RES" $CKR --texture --texture-size 1024 --overwrite
$PH bake "$OUT/results/pifu_ryota" --size 1024 $CK --overwrite
$PH light examples/opencv_building.jpg -o "$OUT/building_light.json" $CK --overwrite
$PH relight "$OUT/results/pifu_ryota" --from examples/skimage_rocket.jpg -o "$OUT/relit_rocket" $CK --overwrite
$PH relight "$OUT/results/pifu_ryota" --light "$OUT/building_light.json" -o "$OUT/relit_building" $CK --overwrite
$PH composite examples/opencv_building.jpg "$OUT/results/pifu_ryota" "$OUT/results/pifu_ryota" \
    -o "$OUT/group.png" $CK --overwrite
