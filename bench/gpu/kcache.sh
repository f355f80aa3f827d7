#!/usr/bin/env bash
# Warp's compiled kernels carried between GPU machines: a fresh machine compiles every module of the solver, the MDP
# kernels, the validation and the eval on first use (~150 s of a teachers4 call's first iteration in session 38, with
# four trainings compiling side by side), and every one of our machines is an sm_90 card with the same Warp, so the
# binaries one machine built load on the next.
#
#   bash bench/gpu/kcache.sh pack FILE     # the cache's device binaries and their .meta as FILE (.tgz)
#   bash bench/gpu/kcache.sh unpack FILE   # FILE into this machine's cache (entries already there are kept)
#
# Run after `source /tmp/hot-gpu/env`. The cache is Warp's (`warp.config.kernel_cache_dir`: WARP_CACHE_PATH, else
# ~/.cache/warp/VERSION). KCACHE_KEEP names the files packed (default "*.cubin *.ptx *.meta": the CUDA binaries and
# the metadata that loading one needs; CPU objects are cheap to rebuild). A module whose source or options changed
# has another hash and compiles again; a stale entry is never loaded for it. The flow (bench/gpu/README.md): after a
# call that trained and validated, `bash bench/gpu/session_c.sh kcache` on the warm machine returns
# warp_kcache.tgz; keep it as .gpu/kcache/warp_kcache.tgz and carry ".gpu/kcache" beside the bundle's last part:
# session_c.sh unpacks it before its first mode.
set -euo pipefail
mode=${1:-}; file=${2:-}
[ -n "$mode" ] && [ -n "$file" ] || { echo "usage: kcache.sh pack|unpack FILE" >&2; exit 2; }
dir=$(python -c "
import warp as wp
wp.config.quiet = True
wp.init()
print(wp.config.kernel_cache_dir)" | tail -1)
case "$mode" in
pack)
  read -ra keep <<< "${KCACHE_KEEP:-*.cubin *.ptx *.meta}"
  args=()
  for k in "${keep[@]}"; do args+=(-o -name "$k"); done
  list=$(mktemp)
  (cd "$dir" && find . -type f \( "${args[@]:1}" \) > "$list")
  n=$(wc -l < "$list")
  [ "$n" -gt 0 ] || { echo "kcache: nothing to pack in $dir (${keep[*]})" >&2; rm -f "$list"; exit 1; }
  tar czf "$file" -C "$dir" -T "$list"
  rm -f "$list"
  echo "kcache: packed $n files of $dir into $file ($(( $(stat -c %s "$file") / 1048576 )) MiB)" ;;
unpack)
  [ -f "$file" ] || { echo "kcache: $file: no such file" >&2; exit 1; }
  n=$(tar tzf "$file" | wc -l)
  tar xzf "$file" -C "$dir" --skip-old-files 2> >(grep -v "skipping existing file" >&2 || true)
  echo "kcache: $n entries of $file in $dir (those already there kept)" ;;
*)
  echo "usage: kcache.sh pack|unpack FILE" >&2; exit 2 ;;
esac
