#!/usr/bin/env bash
# (L) Static checks: ruff lint, ruff format check and mypy (configuration in pyproject.toml),
# with the pinned tools of .venv (set up by scripts/bootstrap.sh).  Runs every tool even when an
# earlier one fails, prints one line per failing tool and exits non-zero if any failed.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=scripts/bootstrap.sh
source "$root/scripts/bootstrap.sh"
set +e  # from here on every tool runs, even when an earlier one fails
cd "$root"
bin="$root/.venv/bin"

failed=()
run() {
  local name=$1
  shift
  echo "lint: $name" >&2
  if ! "$@"; then
    failed+=("$name")
  fi
}
run "ruff check" "$bin/ruff" check .
run "ruff format --check" "$bin/ruff" format --check .
run "mypy" "$bin/mypy"

if ((${#failed[@]})); then
  for name in "${failed[@]}"; do
    echo "lint: FAILED: $name" >&2
  done
  exit 1
fi
echo "lint: OK (ruff check, ruff format --check, mypy)" >&2
