#!/usr/bin/env bash
# How much the detector learns on other renders of the built-in scenarios:
# `toot --strategy bbox --runs 1` on the phases of render seeds 1-15
# (person-finder; car-chaser on seeds 1-10), and person-finder again with
# replay and the weight average. BIN is a release build of clickbait-edge;
# DATA/sN/NAME-PHASE are made by `scenario --name NAME --phase PHASE --seed N`.
set -euo pipefail
BIN=${BIN:-target/release/clickbait-edge}
DATA=${DATA:-seeds}
OUT=${OUT:-sweep}
mkdir -p "$OUT"
run() { # NAME SEED LABEL [EXTRA...]
  local name=$1 seed=$2 label=$3; shift 3
  for phase in train test; do
    local dir=$DATA/s$seed/$name-$phase
    [ -f "$dir/groundtruth.txt" ] || "$BIN" scenario --name "$name" --phase "$phase" --seed "$seed" --out "$dir" > /dev/null
  done
  "$BIN" toot --train "$DATA/s$seed/$name-train" --test "$DATA/s$seed/$name-test" --strategy bbox \
    --runs 1 --out "$OUT/$label-s$seed" --json "$@" > "$OUT/$label-s$seed.json"
}
for s in $(seq 1 15); do run person-finder "$s" pf; done
for s in $(seq 1 10); do run car-chaser "$s" cc; done
for s in $(seq 1 9); do run person-finder "$s" pfra --replay 200 --average 0.98; done
