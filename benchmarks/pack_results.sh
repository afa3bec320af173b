#!/usr/bin/env bash
# Pack a results folder for the device tool: keep only the latest checkpoint of each run
# (enough to resume and to evaluate), then tar the folder into OUT_TGZ.
#
#   bash benchmarks/pack_results.sh results "$OUT/results.tgz"
#   bash benchmarks/pack_results.sh --snapshot results "$OUT/results.tgz"
#
# --snapshot packs while the training still runs (gpu_experiment.sh, every SNAP_EVERY
# seconds): it deletes nothing, leaves out every checkpoint but the latest finished one
# (orbax writes a step under a temporary name and renames it when whole, so a name of
# digits only is finished), and replaces OUT_TGZ only with a whole archive, so a device
# call killed at its limit still brings back its last checkpoint.
set -u
SNAPSHOT=0
if [ "${1:-}" = "--snapshot" ]; then SNAPSHOT=1; shift; fi
RESULTS=${1:?results folder}
OUT_TGZ=${2:?output .tgz}
excludes=()
for ck in "$RESULTS"/runs/*/*/checkpoints; do
  [ -d "$ck" ] || continue
  if [ "$SNAPSHOT" = 1 ]; then
    latest=$(ls -1 "$ck" | grep -E '^[0-9]+$' | sort | tail -n 1)
    for d in "$ck"/*; do
      [ -e "$d" ] && [ "$(basename "$d")" != "$latest" ] && excludes+=("--exclude=$d")
    done
  else
    ls -1d "$ck"/[0-9]* 2>/dev/null | sort | head -n -1 | xargs -r rm -rf
  fi
done
# GNU tar exits 1 when a file changed while it was read (a log being written): the archive
# is still whole.
tar czf "$OUT_TGZ.$$.part" "${excludes[@]}" "$RESULTS"
rc=$?
if [ "$rc" -le 1 ]; then mv -f "$OUT_TGZ.$$.part" "$OUT_TGZ"; exit 0; fi
rm -f "$OUT_TGZ.$$.part"
exit "$rc"
