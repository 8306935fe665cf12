#!/usr/bin/env bash
# (B) The whole test suite: sets up .venv if needed, then runs pytest on 2 cores' worth of
# tiny models and tiny bags.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
source "$root/scripts/bootstrap.sh"
cd "$root"
exec python -m pytest -q test "$@"
