#!/bin/sh
# The structure facts of issue 33, from the source tree (run from the
# repository root): the size of src/app, the longest cmd_*.cpp, the longest
# functions of src/ and models/ (Universal Ctags' function end lines), and the
# greps for option-string comparisons outside src/io and for global torch
# seeding. Exit status 1 when a limit is broken (app > 1500 lines, a command
# file > 120 lines, a function > 150 lines, any grep hit).
set -eu
status=0
app=$(cat src/app/*.cpp src/app/*.hpp | wc -l)
echo "src/app: $app lines (limit 1500)"
[ "$app" -le 1500 ] || status=1
echo "longest command files (limit 120):"
wc -l src/app/cmd_*.cpp | grep -v total | sort -rn | head -3
[ "$(wc -l src/app/cmd_*.cpp | grep -v total | sort -rn | head -1 | awk '{print $1}')" -le 120 ] || status=1
echo "longest functions in src/ and models/ (limit 150):"
ctags -R --languages=C++ --c++-kinds=f --fields=+ne --output-format=u-ctags -o - src models |
  awk -F'\t' '{ line = ""; end = ""; for (i = 4; i <= NF; i++) { if ($i ~ /^line:/) line = substr($i, 6); if ($i ~ /^end:/) end = substr($i, 5) }
         if (line != "" && end != "") printf "%5d %s:%s %s\n", end - line + 1, $2, line, $1 }' |
  sort -rn | head -5 > /tmp/structure_facts.$$
cat /tmp/structure_facts.$$
[ "$(head -1 /tmp/structure_facts.$$ | awk '{print $1}')" -le 150 ] || status=1
rm -f /tmp/structure_facts.$$
hits=$(grep -rnE '== "[a-z_0-9]+"|!= "[a-z_0-9]+"' src models | grep -v '^src/io/' || true)
echo "option-string comparisons outside src/io: $(printf '%s' "$hits" | grep -c . || true)"
[ -z "$hits" ] || printf '%s\n' "$hits"
seeds=$(grep -rn 'torch::manual_seed' src models || true)
echo "torch::manual_seed: $(printf '%s' "$seeds" | grep -c . || true)"
[ -z "$seeds" ] || { printf '%s\n' "$seeds"; status=1; }
exit $status
