# XLA's persistent compilation cache across device calls; sourced by the gpu_*.sh scripts.
#
# JAX reads JAX_COMPILATION_CACHE_DIR itself and skips XLA's compile of any program it has
# there for this card type and jax build (the key holds both, so an H100's entries are
# misses on an H200, not errors). A fresh device machine starts bare (a warm one keeps its
# /tmp between calls), so the cache travels: a .tgz carried in as JAX_CACHE_IN (say
# .snap/jaxcache.tgz, the last call's) is unpacked first, and jax_cache_out packs the grown
# cache to $OUT/jaxcache.tgz, its newest entries only where the whole would not fit what a
# call returns (16 MiB a file).
#
#   . "$(dirname "$0")/jax_cache.sh"; jax_cache_in; ...; jax_cache_out
#
# Scripts that start others (gpu_experiment_terrains.sh, gpu_experiment_pair.sh) set
# JAX_CACHE_NESTED=1 for them, so that one cache is unpacked and packed once per call.

jax_cache_in() {
  export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jaxcache}
  mkdir -p "$JAX_COMPILATION_CACHE_DIR"
  if [ -n "${JAX_CACHE_IN:-}" ] && [ -f "$JAX_CACHE_IN" ]; then
    tar xzf "$JAX_CACHE_IN" -C "$JAX_COMPILATION_CACHE_DIR" \
      && echo "jax cache: $(find "$JAX_COMPILATION_CACHE_DIR" -type f | wc -l) entries from $JAX_CACHE_IN"
  fi
}

jax_cache_out() {
  local out=${1:-$OUT/jaxcache.tgz}
  # What a call may return is 16 MiB a file; JAX_CACHE_OUT_LIMIT (bytes) only for the tests.
  local limit=${JAX_CACHE_OUT_LIMIT:-$((15 * 1024 * 1024))}
  local dir=$JAX_COMPILATION_CACHE_DIR
  [ -n "$(ls -A "$dir" 2>/dev/null)" ] || return 0
  tar czf "$out" -C "$dir" .
  local size total raw keep list tries=0
  size=$(stat -c %s "$out")
  [ "$size" -le "$limit" ] && {
    echo "jax cache: $(find "$dir" -type f | wc -l) entries -> $out"; return 0; }
  # Over the limit: keep the newest entries (tar keeps their times, so these are the latest
  # calls' compiles, the programs a --resume of the same run asks for) and leave the oldest
  # out, aiming at 90% of the limit through the full pack's compression ratio, then 20%
  # less for each try that still comes out over. Without this the whole cache would be lost
  # once it outgrew the limit, and every later call would compile from nothing.
  total=$(find "$dir" -type f | wc -l)
  raw=$(find "$dir" -type f -printf '%s\n' | awk '{s += $1} END {print s + 0}')
  keep=$(awk -v r="$raw" -v l="$limit" -v z="$size" 'BEGIN {printf "%d", r * 0.9 * l / z}')
  list=$(mktemp)
  while [ "$tries" -lt 5 ]; do
    find "$dir" -type f -printf '%T@ %s %P\n' | sort -rn \
      | awk -v k="$keep" '{s += $2; if (s > k) exit; sub(/^[^ ]+ [^ ]+ /, ""); print}' > "$list"
    tar czf "$out" -C "$dir" -T "$list"
    size=$(stat -c %s "$out")
    [ "$size" -le "$limit" ] && [ -s "$list" ] && break
    keep=$((keep * 4 / 5)); tries=$((tries + 1))
  done
  if [ "$size" -le "$limit" ] && [ -s "$list" ]; then
    echo "jax cache: the newest $(wc -l < "$list") of $total entries -> $out ($(du -h "$out" | cut -f1)); the oldest left out to fit $((limit / 1024 / 1024)) MiB"
  else
    echo "jax cache: over the $((limit / 1024 / 1024)) MiB a call may return even trimmed; left out"
    rm -f "$out"
  fi
  rm -f "$list"
}
