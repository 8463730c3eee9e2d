#!/bin/bash
# TS3 (10 modules, seeds 0-1), faf1 plans executed physically with and without `--physics gear-tuned`
# (issue 15, section 2); as ../run.sh, one case at a time. Logs and loads are kept beside this file.
cd "$(dirname "$0")/../../../.."  # the repository root
R=runs/physics_planning_ts3
one() {
  local d=$R/$1; shift
  rm -rf $d && mkdir -p $d
  .venv/bin/donuts plan "$@" --out $d/plan.json > $d/plan.log 2>&1 || { echo "$d: plan failed"; return; }
  echo "load before: $(uptime)" > $d/load.txt
  nice -n 5 .venv/bin/donuts execute $d/plan.json --profile gear-tuned --out $d/execution.json --no-progress > $d/exec.log 2>&1
  echo "rc=$? load after: $(uptime)" >> $d/load.txt
  echo "$d: $(tail -1 $d/exec.log)"
}
for s in 0 1; do
  one ts3_s${s}_faf1 --scenario ts3 --seed $s --planner faf1
  one ts3_s${s}_faf1_physics --scenario ts3 --seed $s --planner faf1 --physics gear-tuned
done
