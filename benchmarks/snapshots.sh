# Periodic snapshots of a results folder while a device call trains; sourced by the
# gpu_*.sh scripts that train into RESULTS/runs/<terrain>/<name>/.
#
# The device tool kills a call at its limit, and the machine's start-up counts against the
# session's device time, so the limit can come before the training's own budget. Every
# SNAP_EVERY seconds (default 60; 0: never) $PACK is replaced by a whole snapshot
# (pack_results.sh --snapshot: the latest finished checkpoint of each run, the logs), so a
# killed call still returns what it had.
#
#   . "$(dirname "$0")/snapshots.sh"; snapshots_start "$RESULTS" "$PACK"; ...; snapshots_stop

snapshots_start() {
  local results=$1 pack=$2 every=${SNAP_EVERY:-60} here
  here=$(dirname "${BASH_SOURCE[0]}")
  _snap_stop=$(mktemp -u)  # its existence ends the loop (after a pack in progress)
  _snapper=""
  [ "$every" -gt 0 ] || return 0
  (t=0
   while sleep 1 && [ ! -e "$_snap_stop" ]; do
     t=$((t + 1))
     [ $((t % every)) -eq 0 ] && bash "$here/pack_results.sh" --snapshot "$results" "$pack"
   done) &
  _snapper=$!
}

# Stop the loop and wait for a snapshot being written, so it cannot replace the final pack.
snapshots_stop() {
  [ -n "${_snapper:-}" ] || return 0
  touch "$_snap_stop"
  wait "$_snapper"
  rm -f "$_snap_stop"
  _snapper=""
}
