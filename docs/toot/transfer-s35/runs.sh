#!/usr/bin/env bash
# Session 35's runs, from a folder holding the release binary as ./cb and
# the seed-1 renders under data/ (`scenario --name car-chaser --phase
# train|test --seed 1 --out data/car-chaser-train` and so on, as in
# session 31). Each is one bbox run; AP every 50 train frames (25 on
# person-finder, 100 on the long folders).
set -euo pipefail
here=$(dirname "$0")
run() { out=$1; shift; ./cb toot --strategy bbox --runs 1 --seed 1 --json --out "$out" "$@" > "$out.json"; }

# The paper's protocol, for comparison (session 34's runs, the same binary
# but for decoys, which are off here).
run cc-paper-s1 --train data/car-chaser-train --test data/car-chaser-test --eval-every 50
run pf-paper-s1 --train data/person-finder-train --test data/person-finder-test --eval-every 25

# The test phase trained on itself: in time order, twice in time order,
# and shuffled, each frame 4 times (diagnostics: a test phase is never a
# train phase in the benchmark).
python3 "$here/folders.py" data/car-chaser-test cc-test-x2 x2
python3 "$here/folders.py" data/car-chaser-test cc-test-shuf4 shuf4
run oracle-x1 --train data/car-chaser-test --test data/car-chaser-test --eval-every 50
run oracle-x2 --train cc-test-x2 --test data/car-chaser-test --eval-every 100
run oracle-shuf4 --train cc-test-shuf4 --test data/car-chaser-test --eval-every 100
python3 "$here/folders.py" data/person-finder-test pf-test-shuf4 shuf4
run pf-oracle-x1 --train data/person-finder-test --test data/person-finder-test --eval-every 25
run pf-oracle-shuf4 --train pf-test-shuf4 --test data/person-finder-test --eval-every 50

# The train phase in a shuffled order (all its frames once; this uses
# frames before they are seen, so it is a diagnostic, not a strategy).
python3 "$here/folders.py" data/car-chaser-train cc-train-shuf1 shuf1
run shuf1 --train cc-train-shuf1 --test data/car-chaser-test --eval-every 100
python3 "$here/folders.py" data/person-finder-train pf-train-shuf1 shuf1
run pf-shuf1 --train pf-train-shuf1 --test data/person-finder-test --eval-every 25

# Frozen layers (fz15: backbone, layers 0-13; fz23: every layer, heads
# only) were a throwaway build reading CB_FREEZE_BELOW (Adam skipped the
# layers below it); not in the code.

# The past in shuffled order, online: --replay-batch (428267e). The
# seed-1..3 runs were made with a throwaway build of the same rule, and
# the five-run figures below with 428267e itself (its first run is the
# seed-1 run's AP to the digit).
for s in 1 2 3; do
  ./cb toot --strategy bbox --runs 1 --seed $s --replay 200 --replay-batch --json \
    --train data/person-finder-train --test data/person-finder-test --eval-every 25 --out pf-whole-s$s > pf-whole-s$s.json
done
run cc-whole-s1 --train data/car-chaser-train --test data/car-chaser-test --eval-every 50 --replay 200 --replay-batch
./cb toot --strategy bbox --runs 5 --seed 1 --replay 200 --replay-batch --json \
  --train data/person-finder-train --test data/person-finder-test --eval-every 25 --out pf-rb-r5 > pf-rb-r5.json

# The figure.
python3 "$here/curves.py" curves.png "car-chaser: AP on its test phase, seed 1" target=0.422 \
  "test phase itself, time order=oracle-x1/rounds.csv" "test phase itself, shuffled, 4 epochs=oracle-shuf4/rounds.csv" \
  "train route, time order (the paper)=cc-paper-s1/rounds.csv" "train route, shuffled=shuf1/rounds.csv" \
  "train route, --replay 200 --replay-batch=cc-whole-s1/rounds.csv" -- \
  "person-finder: AP on its test phase, seed 1" target=0.297 \
  "test phase itself, time order=pf-oracle-x1/rounds.csv" "test phase itself, shuffled, 4 epochs=pf-oracle-shuf4/rounds.csv" \
  "train route, time order (the paper)=pf-paper-s1/rounds.csv" "train route, shuffled=pf-shuf1/rounds.csv" \
  "train route, --replay 200 --replay-batch=pf-whole-s1/rounds.csv"

# The new frame back as the raw view (a throwaway build reading CB_NEW_RAW:
# batch[0] became the new event's frame at the input size); not in the code.
for s in 1 2; do
  CB_NEW_RAW=1 ./cb toot --strategy bbox --runs 1 --seed $s --replay 200 --replay-batch --json \
    --train data/person-finder-train --test data/person-finder-test --eval-every 25 --out pf-newraw-s$s > pf-newraw-s$s.json
done
