#!/bin/sh
# Two pirl binaries side by side on the feature polish (the encoder's fused
# third-order jet): for each encoder, the same short Adam phase (20 steps)
# then POLISH L-BFGS iterations on 5,000 states of features_3d in POLISH_DTYPE,
# once per binary, alternating, REPEAT times. Prints each run's polish
# iterations per second (metrics.json → polish.train_s), the ratio B/A of
# the medians, the minor page faults of each process (/usr/bin/time %R), and
# whether the two binaries' losses after the polish are bitwise equal. One
# thread. Made for changes that must not move a bit but should save time,
# such as the jet's reused workspace (2026-12-20).
#
# usage: experiments/benchmarks/polish_ab.sh A B [OUT] [ENCODERS]
#   A, B      the two pirl binaries (A: the baseline)
#   OUT       scratch folder (default runs/benchmarks/polish_ab)
#   ENCODERS  encoders, space-separated (default "[16,64,128,64,16] [64,128,128,128,64]")
# POLISH: iterations per run (default 40); POLISH_DTYPE (default float64);
# REPEAT (default 2).
set -eu
A=$1
B=$2
OUT=${3:-runs/benchmarks/polish_ab}
ENCODERS=${4:-"[16,64,128,64,16] [64,128,128,128,64]"}
POLISH=${POLISH:-40}
POLISH_DTYPE=${POLISH_DTYPE:-float64}
REPEAT=${REPEAT:-2}
mkdir -p "$OUT"
machine=$(grep -m1 "model name" /proc/cpuinfo | sed 's/.*: //')
echo "machine: $machine ($(nproc) cores), $(date -u "+%Y-%m-%d %H:%M") UTC; $POLISH $POLISH_DTYPE polish iterations" \
  "on 5000 states, 1 thread, $REPEAT runs per binary, alternating"
echo "A: $A"
echo "B: $B"
for e in $ENCODERS; do
  r=1
  while [ "$r" -le "$REPEAT" ]; do
    for which in A B; do
      if [ "$which" = A ]; then bin=$A; else bin=$B; fi
      /usr/bin/time -f "%R" -o "$OUT/$which.$r.faults" "$bin" features experiments/features_3d.json --threads 1 -q \
        --out "$OUT/$which.$r" --set autoencoder.restarts=1 --set "autoencoder.encoder=$e" \
        --set autoencoder.epochs=1 --set autoencoder.iterations=20 --set autoencoder.polish_steps="$POLISH" \
        --set autoencoder.polish_dtype="$POLISH_DTYPE" --set autoencoder.refit_steps=0 > "$OUT/$which.$r.log" 2>&1
    done
    r=$((r + 1))
  done
  /usr/bin/python3 - "$OUT" "$e" "$REPEAT" <<'PY'
import json, statistics, sys
out, enc, repeat = sys.argv[1], sys.argv[2], int(sys.argv[3])
rows = {}
for w in ("A", "B"):
    runs = []
    for r in range(1, repeat + 1):
        p = json.load(open(f"{out}/{w}.{r}/metrics.json"))["polish"]
        faults = int(open(f"{out}/{w}.{r}.faults").read().split()[-1])
        runs.append((p["iterations"] / p["train_s"], faults, p["loss_after"]))
    rows[w] = runs
med = {w: statistics.median(x[0] for x in rows[w]) for w in rows}
same = all(a[2] == b[2] for a, b in zip(rows["A"], rows["B"]))
print("%-22s | A it/s %s | B it/s %s | B/A %.2fx | faults A %s, B %s | loss after %r, bitwise equal: %s" % (
    enc, " ".join("%.3f" % x[0] for x in rows["A"]), " ".join("%.3f" % x[0] for x in rows["B"]),
    med["B"] / med["A"], "/".join(str(x[1]) for x in rows["A"]), "/".join(str(x[1]) for x in rows["B"]),
    rows["A"][0][2], "yes" if same else "NO"))
PY
done
