#!/bin/bash
# The main job (`python -m selfsup_geo.train`) with the render cache filled first (data.prefill=true, the default)
# and without (false), each run with an empty cache of its own, in the order given; each under /usr/bin/time -v,
# tabulated by benchmarks/main_job_report.py (docs/benchmarks.md, "The main job"). Run it on an idle machine.
#   bash benchmarks/main_job_prefill_ab.sh /tmp/prefill_ab off_1 on_1 off_2 on_2
set -eu
out=$(realpath -m "$1"); shift; mkdir -p "$out"
repo=$(cd "$(dirname "$0")/.." && pwd)
for tag in "$@"; do
  mode=${tag%%_*}
  cache="$out/cache_$tag"
  rm -rf "$cache" && mkdir -p "$cache"
  prefill=true; [ "$mode" = off ] && prefill=false
  echo "$tag start $(date)"
  (cd "$repo" && /usr/bin/time -v python -m selfsup_geo.train data.cache_dir="$cache" data.prefill=$prefill \
      hydra.run.dir="$out/$tag" > "$out/$tag.log" 2> "$out/$tag.time")
  rm -rf "$cache"
done
echo "end $(date)"
