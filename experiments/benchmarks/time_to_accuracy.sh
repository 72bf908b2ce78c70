#!/bin/sh
# Time-to-accuracy on value-3d with the paper code's cost scaling (issue 8):
# the training wall time of short Adam + L-BFGS schedules, each trained on the
# same reduced Monte Carlo dataset (1000 paths per grid point), and the test
# error at t = 0.5 against the exact Riccati reference. One intra-op thread
# (pirl's default). A schedule "reaches 1 %" when its test error is <= 1 %;
# its training wall time bounds the time to that accuracy from above.
#
# usage: experiments/benchmarks/time_to_accuracy.sh [PIRL] [OUT] [SEEDS]
#   PIRL   the pirl binary (default ./build/pirl)
#   OUT    scratch folder (default runs/benchmarks/time_to_accuracy)
#   SEEDS  training seeds per schedule (default "1 2 3")
# Schedules: TTA_SCHEDULES="adam:lbfgs ..." (default below); TTA_SETS adds
# --set assignments to every training (e.g. "train.derivatives=autograd").
set -eu
PIRL=${1:-./build/pirl}
OUT=${2:-runs/benchmarks/time_to_accuracy}
SEEDS=${3:-"1 2 3"}
SCHEDULES=${TTA_SCHEDULES:-"6000:2000 4000:1000 3000:500 2000:1000 1000:500"}
EXTRA=""
for a in ${TTA_SETS:-}; do EXTRA="$EXTRA --set $a"; done
CFG=experiments/value_3d_code.json
mkdir -p "$OUT"
"$PIRL" simulate "$CFG" --out "$OUT/data" --threads 1 -q > /dev/null
machine=$(grep -m1 "model name" /proc/cpuinfo | sed 's/.*: //')
echo "machine: $machine ($(nproc) cores), $(date -u +%Y-%m-%d)"
echo "data: $OUT/data/dataset.csv (pirl simulate $CFG)${TTA_SETS:+; sets: $TTA_SETS}"
printf '%-11s %4s | %8s %8s | %s\n' schedule seed train_s pct_err "reaches 1 %"
for s in $SCHEDULES; do
  adam=${s%%:*}
  lbfgs=${s##*:}
  for seed in $SEEDS; do
    dir="$OUT/a${adam}_l${lbfgs}_s${seed}"
    "$PIRL" train "$CFG" --data "$OUT/data/dataset.csv" --seed "$seed" -q --out "$dir" \
      --set train.adam_steps="$adam" --set train.lbfgs_steps="$lbfgs" $EXTRA > /dev/null
    /usr/bin/python3 - "$dir/metrics.json" "$adam:$lbfgs" "$seed" <<'EOF'
import json, sys
m = json.load(open(sys.argv[1]))
t, e = m["train_s"], m["test"]["pct_err"]
print("%-11s %4s | %8.1f %8.3f | %s" % (sys.argv[2], sys.argv[3], t, e, "yes" if e <= 1.0 else "no"))
EOF
  done
done
