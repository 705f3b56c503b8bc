#!/bin/bash
# Session 31: the finer map (`ssd-light-fine`) made the default, and the runs
# that decided it. Run in a scratch folder holding a release build as ./cb,
# REPO the checkout. Runs went two side by side on the 2-core host except
# where a timing is reported (then alone).
set -e
REPO=${REPO:?set REPO to the checkout}
W=$REPO/models/ssd-light-fine.safetensors
./cb scenario --all --out data --seed 1
mkdir -p out
# Car-chaser with replay, one run per augmentation seed (bbox 1-3; click and track seed 1).
for s in 1 2 3; do
  ./cb toot --train data/car-chaser-train --test data/car-chaser-test --strategy bbox --runs 1 --seed $s \
    --weights $W --replay 200 --out out/replay-bbox-car-chaser-s$s --json > out/replay-bbox-car-chaser-s$s.json
done
for st in click track; do
  ./cb toot --train data/car-chaser-train --test data/car-chaser-test --strategy $st --runs 1 --seed 1 \
    --weights $W --replay 200 --out out/replay-$st-car-chaser-s1 --json > out/replay-$st-car-chaser-s1.json
done
# Person-finder's five runs with replay (docs/toot/runs5-pf-fine-replay-s31/).
./cb toot-compare --train data/person-finder-train --test data/person-finder-test --runs 5 \
  --strategies bbox,click,track --weights $W --replay 200 --out tc5-pf-fr --json > tc5-pf-fr.json
# Round cost, each model twice, interleaved, nothing else running (docs/toot/fine-s31/bench.json).
for r in 1 2; do for m in ssd-light ssd-light-fine; do ./cb bench --model $m --iters 20 --json; done; done
# The README's first command with the new default, alone (docs/toot/runs1-s31/), and the
# same on the same renders with the old default weights (docs/toot/runs1-light-s31/).
./cb toot-compare --runs 1 --out toot
./cb toot-compare --runs 1 --data data --weights $REPO/models/ssd-light.safetensors --out tc1-light
# Every strategy with replay, one run (docs/toot/runs1-replay-s31/).
./cb toot-compare --runs 1 --data data --replay 200 --out tc1-replay
