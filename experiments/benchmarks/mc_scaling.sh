#!/bin/sh
# Monte Carlo scaling over processes: `pirl launch -n N -- simulate` against
# one process with one thread, side by side (alternating, REPS times), on
# experiments/benchmarks/mc_value_1000d.json. Prints the sampler's paths/s
# (metrics.json, from the start of sampling to the merged statistics, the
# exchange between ranks included), the command's wall time (process start,
# LibTorch load and rendezvous included) and the ratios; checks that every
# dataset is byte-identical to the single-process one. For reference, one
# process with N threads runs in the same rep (what N cores give a process).
# The last column is the command-wall speedup over the paths/s speedup: what
# a user sees of the sampler's own speedup (issue 35's target: >= 0.9).
# usage: experiments/benchmarks/mc_scaling.sh [PIRL] [N] [REPS]
set -eu
PIRL=${1:-./build/pirl}
N=${2:-2}
REPS=${3:-3}
CFG=experiments/benchmarks/mc_value_1000d.json
OUT=${TMPDIR:-/tmp}/pirl_mc_scaling
rm -rf "$OUT"
mkdir -p "$OUT"
now() { date +%s.%N; }
pps() { python3 -c "import json,sys; m=json.load(open(sys.argv[1])); print(m['paths_per_s'], m['normals_per_cpu_s'])" "$1/metrics.json"; }
for r in $(seq 1 "$REPS"); do
  t0=$(now); "$PIRL" simulate "$CFG" --threads 1 -q --out "$OUT/one_$r" >/dev/null; t1=$(now)
  "$PIRL" launch -n "$N" -- simulate "$CFG" --threads 1 -q --out "$OUT/n_$r" >/dev/null; t2=$(now)
  "$PIRL" simulate "$CFG" --threads "$N" -q --out "$OUT/t_$r" >/dev/null
  cmp -s "$OUT/one_$r/dataset.csv" "$OUT/n_$r/dataset.csv" || { echo "rep $r: datasets differ"; exit 1; }
  python3 -c "
import sys
a,ca,b,cb,w1,w2=map(float,sys.argv[1:7]); n=sys.argv[7]; c=float(sys.argv[9])
print(f'rep {sys.argv[8]}: 1 process x 1 thread {a:7.0f} paths/s ({w1:5.2f} s wall) | launch -n {n} {b:7.0f} paths/s '
      f'({w2:5.2f} s wall) | throughput {b/a:4.2f}x, command wall {w1/w2:4.2f}x, normals per CPU-second {cb/ca:4.2f}x'
      f' | 1 process x {n} threads: {c/a:4.2f}x | whole-process / internal speedup {(w1/w2)/(b/a):4.2f} (target >= 0.9)')
" $(pps "$OUT/one_$r") $(pps "$OUT/n_$r") "$(echo "$t1 - $t0" | bc)" "$(echo "$t2 - $t1" | bc)" "$N" "$r" $(pps "$OUT/t_$r")
done
echo "datasets byte-identical in every rep"
