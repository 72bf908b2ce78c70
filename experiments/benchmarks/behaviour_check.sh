#!/bin/sh
# Behaviour check of a refactor: runs the same commands with two pirl
# binaries (same seed, one thread) and compares what they wrote:
#   metrics.json        every figure equal, timings and dates aside
#   dataset.csv, reference.csv   byte-identical; other csv files equal but
#                       for timing columns; run-directory paths are masked
#   model.pt, encoder.pt   the TorchScript parameters bit-identical
# The cases are the ones of issue 33: run (quickstart, safety_3d), control
# (control_3d), features (features_3d and features_loop_3d, smoke scale), the
# suite at smoke scale, and interrupted-then-resumed train, features and
# simulate runs of NEW, compared against uninterrupted runs of BASE.
#
# usage: experiments/benchmarks/behaviour_check.sh BASE_PIRL NEW_PIRL [WORKDIR] [CASE...]
# BASE's outputs are kept in WORKDIR/base/<case> with the binary's checksum
# and reused while it matches, so checking a new build reruns only NEW.
# Exit status 0 when every case agrees, 1 otherwise.
set -eu
BASE=$1
NEW=$2
WORK=${3:-${TMPDIR:-/tmp}/pirl_behaviour}
shift 2
[ $# -gt 0 ] && shift
CASES=${*:-"quickstart safety control features features_loop suite resume_train resume_features resume_simulate"}
PY=/usr/bin/python3  # Debian's python3-torch lives here; the first python3 on PATH may lack it
mkdir -p "$WORK/base" "$WORK/new"
sum=$(sha256sum "$BASE" | cut -c1-16)

# run_case BIN OUTDIR CASE: the commands of one case.
run_case() {
  bin=$1 out=$2 case=$3
  case $case in
    quickstart) "$bin" run experiments/quickstart.json --out "$out" -q ;;
    safety) "$bin" run experiments/safety_3d.json --out "$out" -q ;;
    control) "$bin" control experiments/control_3d.json --out "$out" -q ;;
    features) "$bin" features experiments/features_3d.json --set scale=smoke --out "$out" -q ;;
    features_loop) "$bin" features experiments/features_loop_3d.json --set scale=smoke --out "$out" -q ;;
    suite) "$bin" suite experiments/suite.json --set scale=smoke --out "$out" -q ;;
    resume_train | resume_features | resume_simulate) resumed "$bin" "$out" "${case#resume_}" ;;
    *) echo "unknown case $case" >&2; return 2 ;;
  esac
}

# The interrupted runs: BASE runs them uninterrupted; NEW is sent SIGINT once
# its first checkpoint exists (or, for simulate, shortly after it starts) and
# then resumed.
tmp_config() {
  case $1 in
    train) printf '%s' '{"base": "'"$PWD"'/tests/data/configs/train_ok.json", "train": {"hidden": [16, 16], "collocation": 100, "adam_steps": 1500, "lbfgs_steps": 50, "lbfgs_chunk": 10, "checkpoint_every": 50, "log_every": 50, "resample_every": 250}}' ;;
    simulate) printf '%s' '{"base": "'"$PWD"'/tests/data/configs/train_ok.json", "simulate": {"paths": 60000, "dt_sim": 0.01, "block": 64}}' ;;
  esac
}
resumed() {
  bin=$1 out=$2 what=$3
  mkdir -p "$out"
  case $what in
    train) cfg="$out/../train_resume.json"; tmp_config train >"$cfg"; cmd="train $cfg --data exact"; mark=checkpoint.pt ;;
    simulate) cfg="$out/../simulate_resume.json"; tmp_config simulate >"$cfg"; cmd="simulate $cfg"; mark=metrics.json ;;
    features) cmd="features experiments/features_3d.json --set scale=smoke --set autoencoder.restarts=1 --set autoencoder.iterations=600"; mark=checkpoint.pt ;;
  esac
  if [ "$bin" = "$BASE" ]; then
    # shellcheck disable=SC2086
    "$bin" $cmd --out "$out" -q
    return
  fi
  # shellcheck disable=SC2086
  "$bin" $cmd --out "$out" -q &
  pid=$!
  if [ "$what" = simulate ]; then
    sleep 1.5
  else
    i=0
    while [ ! -e "$out/$mark" ] && [ $i -lt 1200 ]; do sleep 0.1; i=$((i + 1)); done
  fi
  kill -INT $pid 2>/dev/null || true
  rc=0
  wait $pid || rc=$?
  echo "  interrupted: exit $rc"
  # shellcheck disable=SC2086
  "$bin" $cmd --out "$out" -q --resume
}

compare() {
  $PY - "$1" "$2" "$3" <<'EOF'
import json, os, re, sys
a_dir, b_dir, case = sys.argv[1], sys.argv[2], sys.argv[3]
# Timings, rates, dates and machine names differ between any two runs.
volatile = re.compile(r'(^|_)(s|wall_s|cpu_s|seconds|per_s|date|machine|time)$|_s$|per_s|per_cpu_s|rng_|^rate$|^s_per_|^eta|^resumed_from$|lacks_earlier')
# A resumed run counts the work of its own invocation (the normals it drew).
resumed_counts = re.compile(r'^normals$') if case.startswith('resume_') else None
diffs = []
def cmp(a, b, path):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if volatile.search(k) or (resumed_counts and resumed_counts.search(k)):
                continue
            if k not in a or k not in b:
                diffs.append(f"{path}.{k}: only in {'new' if k in b else 'base'}")
            else:
                cmp(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            diffs.append(f"{path}: {len(a)} vs {len(b)} entries")
        for i, (x, y) in enumerate(zip(a, b)):
            cmp(x, y, f"{path}[{i}]")
    elif a != b:
        diffs.append(f"{path}: {a!r} vs {b!r}")
# Run-directory paths: WORKDIR/{base,new}/<case>, wherever WORKDIR was.
run_path = re.compile(r'(/[^\s\'"]*)?/(base|new)/' + re.escape(case))
def norm(v, root):
    return run_path.sub('<RUN>', v.replace(root, '<RUN>')) if isinstance(v, str) else v
def strip_paths(j, root):
    if isinstance(j, dict):
        return {k: strip_paths(v, root) for k, v in j.items()}
    if isinstance(j, list):
        return [strip_paths(v, root) for v in j]
    return norm(j, root)
def csv_rows(p):
    # Columns named like timings (wall_s, train_s, ...) are dropped.
    lines = open(p).read().splitlines()
    if not lines:
        return lines
    head = lines[0].split(',')
    keep = [i for i, h in enumerate(head) if not volatile.search(h)]
    return [','.join(c for i, c in enumerate(l.split(',')) if i in keep) for l in lines]
files = 0
for root, _, names in os.walk(a_dir):
    for n in names:
        pa = os.path.join(root, n)
        rel = os.path.relpath(pa, a_dir)
        pb = os.path.join(b_dir, rel)
        if n.endswith(('.partial.csv', '.checkpoint')) or 'checkpoint' in n:
            continue
        if not os.path.exists(pb):
            if n.endswith(('.json', '.csv', '.pt')):
                diffs.append(f"{rel}: missing in new")
            continue
        if n.endswith('.json') and n != 'config.resolved.json' and not n.endswith('.meta.json'):
            ja = strip_paths(json.load(open(pa)), os.path.abspath(a_dir))
            jb = strip_paths(json.load(open(pb)), os.path.abspath(b_dir))
            ja = strip_paths(ja, a_dir); jb = strip_paths(jb, b_dir)
            cmp(ja, jb, rel)
            files += 1
        elif n.endswith('.csv'):
            if n in ('dataset.csv', 'reference.csv'):
                same = open(pa, 'rb').read() == open(pb, 'rb').read()
            else:
                same = csv_rows(pa) == csv_rows(pb)
            if not same:
                diffs.append(f"{rel}: differs")
            files += 1
        elif n.endswith('.pt'):
            import torch
            ma, mb = torch.jit.load(pa), torch.jit.load(pb)
            sa = dict(ma.named_parameters()); sb = dict(mb.named_parameters())
            sa.update(dict(ma.named_buffers())); sb.update(dict(mb.named_buffers()))
            if sa.keys() != sb.keys() or any(not torch.equal(sa[k], sb[k]) for k in sa):
                diffs.append(f"{rel}: parameters differ")
            files += 1
for d in diffs[:40]:
    print("  DIFF", d)
print(f"  {files} files compared, {len(diffs)} differences")
sys.exit(1 if diffs else 0)
EOF
}

status=0
for c in $CASES; do
  echo "== $c"
  b="$WORK/base/$c"
  if [ ! -f "$b.ok" ] || [ "$(cat "$b.ok")" != "$sum" ]; then
    rm -rf "$b"
    t0=$(date +%s)
    run_case "$BASE" "$b" "$c" >"$b.log" 2>&1 || { echo "  base failed (see $b.log)"; status=1; continue; }
    echo "$sum" >"$b.ok"
    echo "  base: $(($(date +%s) - t0)) s"
  fi
  n="$WORK/new/$c"
  rm -rf "$n"
  t0=$(date +%s)
  run_case "$NEW" "$n" "$c" >"$n.log" 2>&1 || { echo "  new failed (see $n.log)"; status=1; continue; }
  echo "  new: $(($(date +%s) - t0)) s"
  compare "$b" "$n" "$c" || status=1
done
exit $status
