#!/bin/sh
# Full-dimensional Monte Carlo paths/s of a drift written in Python (TorchScript
# problem module, experiments/own/cubic.pt) against the same drift built in
# (system.drift.type = cubic), on the same system, one after the other.
#   sh experiments/benchmarks/module_drift.sh [PIRL] [THREADS] [REPS]
set -eu
PIRL=${1:-./build/pirl}
THREADS=${2:-1}
REPS=${3:-3}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
rate() {  # paths/s of one simulate run
  "$PIRL" simulate experiments/own/cubic.json --threads "$THREADS" -q --out "$OUT/$1" $2 >/dev/null
  /usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['paths_per_s'])" "$OUT/$1/metrics.json"
}
echo "machine: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $THREADS thread(s); n = 100, 4 starts x 8192 paths x 100 steps (dt_sim 0.01, block 256)"
echo "rep | built-in cubic paths/s | module cubic paths/s | module / built-in"
i=1
while [ "$i" -le "$REPS" ]; do
  b=$(rate builtin$i "--set system.drift.type=cubic")
  m=$(rate module$i "")
  /usr/bin/python3 -c "import sys; b, m = float(sys.argv[1]), float(sys.argv[2]); print('%s | %.0f | %.0f | %.3f' % (sys.argv[3], b, m, m / b))" "$b" "$m" "$i"
  i=$((i + 1))
done
