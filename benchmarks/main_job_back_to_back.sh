#!/bin/bash
# The main job (`python -m selfsup_geo.train`, no arguments) of an older commit against this checkout, back to back:
# the old code from a `git worktree`, then this code with an empty render cache, then (with "warm") this code again
# with the cache the cold run filled. Each under /usr/bin/time -v; run it on an otherwise idle machine, then
# tabulate with benchmarks/main_job_report.py (docs/benchmarks.md, "The main job").
#   bash benchmarks/main_job_back_to_back.sh f328045 /tmp/main_job [warm]
set -eu
old=$1; out=$(realpath -m "$2"); mode=${3:-}
repo=$(cd "$(dirname "$0")/.." && pwd); tree=/tmp/main_job_tree_$old; cache=$out/render_cache
mkdir -p "$out"
[ -d "$tree" ] || git -C "$repo" worktree add --detach "$tree" "$old" >/dev/null
echo "old ($old) start $(date)"
(cd "$tree" && PYTHONPATH="$tree" /usr/bin/time -v python -m selfsup_geo.train hydra.run.dir="$out/old" \
    > "$out/old.log" 2> "$out/old.time")
rm -rf "$cache" && mkdir -p "$cache"
echo "new, cold cache, start $(date)"
(cd "$repo" && /usr/bin/time -v python -m selfsup_geo.train data.cache_dir="$cache" hydra.run.dir="$out/new_cold" \
    > "$out/new_cold.log" 2> "$out/new_cold.time")
if [ "$mode" = warm ]; then
  echo "new, warm cache, start $(date)"
  (cd "$repo" && /usr/bin/time -v python -m selfsup_geo.train data.cache_dir="$cache" hydra.run.dir="$out/new_warm" \
      > "$out/new_warm.log" 2> "$out/new_warm.time")
fi
echo "end $(date)"
