#!/bin/bash
# toot bbox, one run, with the ssd-light-fine weights on both scenarios; then its last weights scored on each test phase with the look-alike breakdown.
cd /work/runs/s15
for s in car-chaser person-finder; do
  /usr/bin/time -f "%e s wall, %M KB" ./bin-fine toot --train data/$s-train --test data/$s-test --strategy bbox --runs 1 --weights ${W:-fine.safetensors} --out fine-$s --json > fine-$s.json 2> fine-$s.log
  python3 -c "import json;d=json.load(open('fine-$s.json'));print('$s', {k:d[k] for k in ('p0','p_max','test_coverage')})"
  tail -1 fine-$s.log
done
