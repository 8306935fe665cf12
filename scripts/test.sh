#!/usr/bin/env bash
# (B) The whole test suite: sets up .venv if needed, runs the linters (scripts/lint.sh: a failure
# stops here), then pytest with --strict-markers on 2 cores' worth of tiny models and tiny bags.
#
#   bash scripts/test.sh              everything (what CI runs, through .ci/run)
#   bash scripts/test.sh --fast       all but the tests marked slow, ros or compile (a few
#                                     minutes on 2 cores; the markers: test/conftest.py)
#   bash scripts/test.sh --no-avx512  (with any of the above) numpy, numba and torch on their
#                                     AVX2 code paths, to check that no test depends on one
#                                     CPU's rounding (the default path on an AVX-512 machine)
#   bash scripts/test.sh ARGS...      ARGS go to pytest as they are (-k NAME, -x, a test file...)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
source "$root/scripts/bootstrap.sh"
cd "$root"

pytest_args=()
for arg in "$@"; do
  if [[ "$arg" == --fast ]]; then
    pytest_args+=(-m "not slow and not ros and not compile")
  elif [[ "$arg" == --no-avx512 ]]; then
    # numpy's dispatch (NPY_DISABLE_CPU_FEATURES; a feature this CPU lacks is ignored), the
    # numba kernels' target (its cache keeps one entry per CPU name) and torch's ATen kernels
    export NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"
    export NUMBA_CPU_NAME=haswell
    export ATEN_CPU_CAPABILITY=avx2
  else
    pytest_args+=("$arg")
  fi
done

bash "$root/scripts/lint.sh"
exec python -m pytest -q --strict-markers test "${pytest_args[@]}"
