#!/bin/bash
# Physically executed faf1 plans with and without `--physics gear-tuned` (issue 15, section 2).
# Each case: `donuts plan` (timed) then `donuts execute` (gear-tuned, the executor's defaults), one
# at a time under nice; the load is written next to every run. TS2 6 modules seeds 0-2 with faf1,
# seed 0 with the A* controller; TS1=1 adds TS1 (10 modules, faf1, ~11 min wall each). A case whose execution.json says "complete"/"gave_up" is kept (delete it to redo).
cd "$(dirname "$0")/../../.."  # the repository root
R=runs/physics_planning
mkdir -p $R
one() {  # name, donuts plan arguments...
  local d=$R/$1; shift
  if [ -f $d/execution.json ] && grep -q '"status": "\(complete\|gave_up\)"' $d/execution.json; then
    echo "$d: kept"; return
  fi
  rm -rf $d && mkdir -p $d
  .venv/bin/donuts plan "$@" --out $d/plan.json > $d/plan.log 2>&1 || { echo "$d: plan failed"; return; }
  echo "load before: $(uptime)" > $d/load.txt
  nice -n 10 .venv/bin/donuts execute $d/plan.json --profile gear-tuned --out $d/execution.json --no-progress \
    > $d/exec.log 2>&1
  echo "rc=$? load after: $(uptime)" >> $d/load.txt
  echo "$d: $(tail -1 $d/exec.log)"
}
for s in 0 1 2; do
  one ts2_n6_s${s}_faf1 --scenario ts2 --modules 6 --seed $s --planner faf1
  one ts2_n6_s${s}_faf1_physics --scenario ts2 --modules 6 --seed $s --planner faf1 --physics gear-tuned
done
one ts2_n6_s0_astar --scenario ts2 --modules 6 --seed 0 --planner astar
one ts2_n6_s0_astar_physics --scenario ts2 --modules 6 --seed 0 --planner astar --physics gear-tuned
if [ "${TS1:-0}" = 1 ]; then
  one ts1_faf1 --scenario ts1 --seed 0 --planner faf1
  one ts1_faf1_physics --scenario ts1 --seed 0 --planner faf1 --physics gear-tuned
fi
.venv/bin/python docs/results/physics_planning/summarise.py $R docs/results/physics_planning
