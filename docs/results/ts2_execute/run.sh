#!/bin/bash
cd "$(dirname "$0")/../../.."  # the repository root
mkdir -p runs/ts2_exec
for spec in "6 0" "6 1" "6 2" "10 0" "10 1"; do
  set -- $spec; n=$1; s=$2; d=runs/ts2_exec/n${n}_s${s}
  mkdir -p $d
  .venv/bin/donuts plan --scenario ts2 --modules $n --seed $s --planner faf1 --out $d/plan.json > $d/plan.log 2>&1
  nice -n 5 .venv/bin/donuts execute $d/plan.json --profile gear-tuned --out $d/execution.json --no-progress > $d/exec.log 2>&1
  echo "n=$n seed=$s rc=$?: $(tail -2 $d/exec.log | head -1)"
done
echo DONE
