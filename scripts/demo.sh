#!/usr/bin/env bash
# (A) The main job on the demo data: simulates the demo bags if they are missing
# (deterministic, seeded), replays them through the ROS 2 node graph with the shipped weights,
# prints the live Table II and checks it against the offline `radar-repr evaluate`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
source "$root/scripts/bootstrap.sh"
cd "$root"
exec python -m radar_repr_ros.cli.demo "$@"
