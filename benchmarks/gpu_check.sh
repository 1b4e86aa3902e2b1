#!/usr/bin/env bash
# The device check of issue 15 (docs/benchmarks.md, "Speed on a GPU"): one prepared command, under 5 minutes on an
# H100, that never hangs (gpu_bench.py's own --budget-s 450, then `timeout 480` here).
#
# 1. On the session's own machine (it reaches PyPI), once: the Python packages the device image lacks (kornia,
#    kornia_rs, hydra-core, omegaconf, antlr4; it has torch, lightning, opencv, scipy, ...), as wheels for its
#    Python 3.12 (DEVICE_PYTHON to change), in .device_wheels/ (about 8 MB, ignored through .git/info/exclude):
#        bash benchmarks/gpu_check.sh --fetch
# 2. On the device, the device tool's run with
#        command: bash benchmarks/gpu_check.sh      carry: [".device_wheels"]      timeout_s: 540
#    It prints nvidia-smi, installs the carried wheels offline into /tmp (nothing can be fetched there; no
#    `pip install -e .`: the repository root goes on PYTHONPATH), checks the imports, and runs gpu_bench.py with its
#    defaults (160x608, batch 8, paper nets, fp32 and bf16, both memory formats, data check, DDP). $OUT/gpu_bench.json
#    (written after every section) and $OUT/gpu_bench.log come back. Extra arguments go to gpu_bench.py.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 2
WHEELS=${GPU_CHECK_WHEELS:-.device_wheels}
BINARY=(kornia kornia_rs hydra-core omegaconf)
SDIST_ONLY=(antlr4-python3-runtime)  # 4.9.3 (what omegaconf 2.3 pins) is published as an sdist: built here

pin() {  # the locally installed version of a package, so the device runs what the tests here ran
  local v
  v=$(python -c "import importlib.metadata as m, sys; print(m.version(sys.argv[1]))" "$1" 2>/dev/null) && echo "$1==$v" || echo "$1"
}

if [[ "${1:-}" == "--fetch" ]]; then
  set -e
  mkdir -p "$WHEELS"
  exclude=$(git rev-parse --git-path info/exclude)
  mkdir -p "$(dirname "$exclude")"
  grep -qxF "/$WHEELS/" "$exclude" 2>/dev/null || echo "/$WHEELS/" >>"$exclude"
  py=${DEVICE_PYTHON:-3.12}
  pins=(); for p in "${BINARY[@]}"; do pins+=("$(pin "$p")"); done
  pip download --no-deps --only-binary=:all: --python-version "$py" --implementation cp --abi "cp${py/./}" \
    --platform manylinux2014_x86_64 --platform manylinux_2_28_x86_64 -d "$WHEELS" "${pins[@]}"
  pins=(); for p in "${SDIST_ONLY[@]}"; do pins+=("$(pin "$p")"); done
  pip wheel --no-deps -w "$WHEELS" "${pins[@]}"
  ls -l "$WHEELS"
  exit 0
fi

OUT=${OUT:-/tmp/gpu_check_out}
mkdir -p "$OUT"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
echo "== nvidia-smi"
timeout 30 nvidia-smi || echo "(nvidia-smi failed or is not installed)"
echo "== python packages"
if ! python -c "import kornia, hydra, omegaconf" 2>/dev/null; then
  if compgen -G "$WHEELS/*.whl" >/dev/null; then
    deps=/tmp/gpu_check_pydeps
    timeout 120 python -m pip install --no-index --no-deps --disable-pip-version-check -q --target "$deps" \
      "$WHEELS"/*.whl || echo "(installing the carried wheels failed)"
    export PYTHONPATH="$PYTHONPATH:$deps"
  else
    echo "kornia / hydra / omegaconf are missing and no wheels were carried: run 'bash benchmarks/gpu_check.sh --fetch'"
    echo "here first and carry $WHEELS"
  fi
fi
timeout 120 python -c "
import sys, torch, kornia, hydra, omegaconf, lightning, cv2, selfsup_geo
print('python', sys.version.split()[0], '| torch', torch.__version__, '| cuda', torch.version.cuda,
      '| gpus', torch.cuda.device_count(), '| kornia', kornia.__version__, '| hydra', hydra.__version__,
      '| lightning', lightning.__version__)
" || { echo "imports failed: see above"; exit 3; }

echo "== gpu_bench.py"
timeout -k 15 480 python benchmarks/gpu_bench.py --json "$OUT/gpu_bench.json" "$@" 2>&1 | tee "$OUT/gpu_bench.log"
rc=${PIPESTATUS[0]}
echo "gpu_bench.py exit status $rc (124: stopped by the 480 s timeout; $OUT/gpu_bench.json holds what was measured)"
exit "$rc"
