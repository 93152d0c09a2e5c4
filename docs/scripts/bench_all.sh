#!/usr/bin/env bash
# Every bench once, one after the other, for the "figures within noise" check of docs/BENCHMARKS.md
# (issue 28): the four of the issue-29 quiet table at full size, the others --quick (ird-serve
# full: it has no quick size that BENCHMARKS.md records). Each bench's JSON last line goes to
# OUT/NAME.json, its log to OUT/NAME.log; the load average at each start to OUT/load.txt.
#   bash docs/scripts/bench_all.sh OUT
set -u
out=${1:?give an output folder}
mkdir -p "$out"
run() {
  name=$1; shift
  echo "$name $(cut -d' ' -f1-3 /proc/loadavg) $(date -u +%H:%M:%S)" >> "$out/load.txt"
  ${PREFIX:-} hrirobust bench "$name" "$@" --json > "$out/$name.log" 2>&1
  tail -n 1 "$out/$name.log" > "$out/$name.json"
}
run population
run ppo
run envs
run planner
run sac --quick
run rigid --quick
run palm --quick
run reward-fit --quick
OMP_NUM_THREADS=1 run ird-serve
PREFIX="nice -n 10" run cos --quick
