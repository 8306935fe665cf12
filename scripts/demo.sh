#!/usr/bin/env bash
# (A) The main job on the demo data: simulates the demo bags if they are missing
# (deterministic, seeded) and prints `radar-repr info` for each.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
source "$root/scripts/bootstrap.sh"
cd "$root"
exec python -m radar_repr_ros.cli.demo "$@"
