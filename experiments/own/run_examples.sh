#!/bin/sh
# Runs every "bring your own problem" example (docs/own_problem.md) and prints
# the results table of that page.
#   sh experiments/own/run_examples.sh [PIRL] [THREADS] [OUT]
set -eu
PIRL=${1:-./build/pirl}
THREADS=${2:-2}
OUT=${3:-runs/own}
PY=/usr/bin/python3
mkdir -p "$OUT"
for ex in radial radial_10k radial_sigma radial_safety value_3d; do
  "$PIRL" run "experiments/own/$ex.json" --threads "$THREADS" -q --out "$OUT/$ex" > "$OUT/$ex.log" 2>&1
done
# value_3d built in, with the module config's block size (the same paths)
"$PIRL" run experiments/value_3d.json --threads "$THREADS" -q --set simulate.block=1024 --out "$OUT/value_3d_builtin" > "$OUT/value_3d_builtin.log" 2>&1
# Assumption 1 fails: reduce flags it, run refuses (exit 2), the override runs
"$PIRL" reduce experiments/own/anisotropic.json -q --out "$OUT/anisotropic_reduce" > "$OUT/anisotropic_reduce.log" 2>&1
set +e
"$PIRL" run experiments/own/anisotropic.json -q --out "$OUT/anisotropic_refused" > "$OUT/anisotropic_refused.log" 2>&1
echo "anisotropic without the override: exit $?" > "$OUT/anisotropic_refused.rc"
set -e
"$PIRL" run experiments/own/anisotropic.json --threads "$THREADS" -q --set reduction.allow_inexact=true --out "$OUT/anisotropic" > "$OUT/anisotropic.log" 2>&1
"$PIRL" reduce experiments/own/radial_10k.json -q --out "$OUT/radial_10k_reduce" > "$OUT/radial_10k_reduce.log" 2>&1
"$PIRL" control experiments/own/radial_control.json --threads "$THREADS" -q --out "$OUT/radial_control" > "$OUT/radial_control.log" 2>&1
cat "$OUT/anisotropic_refused.rc"
$PY - "$OUT" <<'PYEOF'
import json, sys, os
out = sys.argv[1]
def m(name):
    return json.load(open(os.path.join(out, name, "metrics.json")))
print("| example | n | reduction | test slice | PINN error vs FD | MC data error | full check: PINN vs MC | within 3 SE | median SE | wall |")
print("|---|---|---|---|---|---|---|---|---|---|")
rows = [("1. radial drift, r and g of their own", "radial"), ("2. the same at n = 10,000", "radial_10k"),
        ("3. state-dependent sigma(x)", "radial_sigma"), ("4. safety: stay in a sphere", "radial_safety"),
        ("5. anisotropic drift (override)", "anisotropic"), ("6. value_3d, all parts in Python", "value_3d"),
        ("6. value_3d built in (same block)", "value_3d_builtin")]
for label, name in rows:
    r = m(name)
    safety = "F" if r.get("reference", {}).get("problem") == "safety" or name == "radial_safety" else "phi"
    t = r["test"]
    fc = r.get("full_check")
    err = ("%.3g abs" % t["abs_err"]) if name == "radial_safety" else ("%.3g %%" % t["pct_err"])
    mc = r["mc"]["test"]
    mce = ("%.3g abs" % mc["abs_err"]) if name == "radial_safety" else ("%.3g %%" % mc["pct_err"])
    if fc:
        fcs = ("%.3g abs" % fc["abs_err"]) if name == "radial_safety" else ("%.3g %%" % fc["pct_err"])
        med = ("%.2g" % fc["median_rel_se"]) if name == "radial_safety" else ("%.2g %%" % (100 * fc["median_rel_se"]))
        fcw = "%.1f %%" % (100 * fc["within_3se"])
    else:
        fcs = fcw = med = "-"
    n = json.load(open(os.path.join(out, name, "config.resolved.json")))["system"]["dim"]
    print("| %s | %d | %s | t = %g | %s | %s | %s | %s | %s | %.0f s |" % (
        label, n, "exact" if r["exact"] else "inexact", t["t"], err, mce, fcs, fcw, med, r["wall_s"]))
red = json.load(open(os.path.join(out, "radial_10k_reduce", "metrics.json")))
print()
print("pirl reduce at n = 10,000: %.2f s (reduction wall time)" % red.get("wall_s", float("nan")))
c = m("radial_control")
print("control, radial system: PINN cost %.5f +- %.5f, zero %.5f +- %.5f" % (
    c["cost"]["pinn"]["mean"], c["cost"]["pinn"]["se"], c["cost"]["zero"]["mean"], c["cost"]["zero"]["se"]))
PYEOF
