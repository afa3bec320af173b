# XLA's persistent compilation cache across device calls; sourced by the gpu_*.sh scripts.
#
# JAX reads JAX_COMPILATION_CACHE_DIR itself and skips XLA's compile of any program it has
# there for this card type and jax build (the key holds both, so an H100's entries are
# misses on an H200, not errors). Every device call starts on a bare machine, so the cache
# travels: a .tgz carried in as JAX_CACHE_IN (say .snap/jaxcache.tgz, the last call's) is
# unpacked first, and jax_cache_out packs the grown cache to $OUT/jaxcache.tgz when it fits
# what a call returns (16 MiB a file).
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
  local limit=$((15 * 1024 * 1024))
  [ -n "$(ls -A "$JAX_COMPILATION_CACHE_DIR" 2>/dev/null)" ] || return 0
  tar czf "$out" -C "$JAX_COMPILATION_CACHE_DIR" .
  if [ "$(stat -c %s "$out")" -gt "$limit" ]; then
    echo "jax cache: $(du -h "$out" | cut -f1) packed, over the 15 MiB a call may return; left out"
    rm -f "$out"
  else
    echo "jax cache: $(find "$JAX_COMPILATION_CACHE_DIR" -type f | wc -l) entries -> $out"
  fi
}
