#!/bin/sh
# Speed of the feature polish's tangential comparison-theorem loss by the
# encoder's fused third-order jet against nested autograd
# (autoencoder.derivatives), side by side in one run: for each encoder, the
# same short Adam phase (20 steps) then POLISH L-BFGS iterations on 5,000
# states of features_3d, once per path, alternating; the polish's own time
# (metrics.json → polish.train_s), iterations per second, their ratio, the
# loss after the polish on each path and the peak resident memory. One thread.
#
# usage: experiments/benchmarks/polish_speed.sh [PIRL] [OUT] [ENCODERS]
#   PIRL      the pirl binary (default ./build/pirl)
#   OUT       scratch folder (default runs/benchmarks/polish_speed)
#   ENCODERS  encoders, space-separated (default "[16] [16,64,128,64,16] [64,128,128,128,64]")
# POLISH: iterations per run (default 20).
set -eu
PIRL=${1:-./build/pirl}
OUT=${2:-runs/benchmarks/polish_speed}
ENCODERS=${3:-"[16] [16,64,128,64,16] [64,128,128,128,64]"}
POLISH=${POLISH:-20}
mkdir -p "$OUT"
machine=$(grep -m1 "model name" /proc/cpuinfo | sed 's/.*: //')
echo "machine: $machine ($(nproc) cores), $(date -u "+%Y-%m-%d %H:%M") UTC; $POLISH polish iterations on 5000 states, 1 thread"
printf '%-22s | %9s %9s | %9s %9s | %7s | %10s %10s | %s\n' encoder jet_s autograd_s jet_it/s ag_it/s speedup \
  jet_loss ag_loss "peak MB jet / autograd"
for e in $ENCODERS; do
  for d in jet autograd; do
    /usr/bin/time -f "%M" -o "$OUT/$d.rss" "$PIRL" features experiments/features_3d.json --threads 1 -q \
      --out "$OUT/$d" --set autoencoder.restarts=1 --set "autoencoder.encoder=$e" --set autoencoder.epochs=1 \
      --set autoencoder.iterations=20 --set autoencoder.polish_steps="$POLISH" --set autoencoder.refit_steps=0 \
      --set autoencoder.derivatives="$d" > "$OUT/$d.log" 2>&1
  done
  /usr/bin/python3 - "$OUT" "$e" <<'PY'
import json, sys
out, enc = sys.argv[1], sys.argv[2]
m = {d: json.load(open(f"{out}/{d}/metrics.json"))["polish"] for d in ("jet", "autograd")}
rss = {d: int(open(f"{out}/{d}.rss").read().split()[-1]) / 1024 for d in ("jet", "autograd")}
j, a = m["jet"], m["autograd"]
print("%-22s | %9.2f %9.2f | %9.3f %9.3f | %6.2fx | %10.4g %10.4g | %.0f / %.0f" % (
    enc, j["train_s"], a["train_s"], j["iterations"] / j["train_s"], a["iterations"] / a["train_s"],
    a["train_s"] / j["train_s"], j["loss_after"], a["loss_after"], rss["jet"], rss["autograd"]))
PY
done
