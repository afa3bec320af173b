#!/usr/bin/env bash
# Pack a results folder for the device tool: keep only the latest checkpoint of each run
# (enough to resume and to evaluate), then tar the folder into OUT_TGZ.
#
#   bash benchmarks/pack_results.sh results "$OUT/results.tgz"
set -u
RESULTS=${1:?results folder}
OUT_TGZ=${2:?output .tgz}
for ck in "$RESULTS"/runs/*/*/checkpoints; do
  [ -d "$ck" ] || continue
  ls -1d "$ck"/[0-9]* 2>/dev/null | sort | head -n -1 | xargs -r rm -rf
done
tar czf "$OUT_TGZ" "$RESULTS"
