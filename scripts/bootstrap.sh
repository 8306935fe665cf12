#!/usr/bin/env bash
# Create or reuse the local virtual environment .venv with the pinned dependencies.
# Sourced by scripts/demo.sh and scripts/test.sh; safe to run again (it only installs what
# changed: a stamp file records the hash of the requirement files).
#
# With a sourced ROS 2 Jazzy (ROS_DISTRO set), the venv sees the system site-packages and
# the ros-jazzy-* PyPI wheels are NOT installed: apt's rclpy is used, never overwritten.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$root/.venv"
python=${PYTHON:-python3}

want_ros_wheels=1
venv_flags=()
if [[ -n "${ROS_DISTRO:-}" ]]; then
  want_ros_wheels=0
  venv_flags+=(--system-site-packages)
  if [[ "${ROS_DISTRO}" != "jazzy" ]]; then
    echo "bootstrap: warning: sourced ROS is '${ROS_DISTRO}', this package targets jazzy" >&2
  fi
fi

if [[ ! -x "$venv/bin/python" ]]; then
  echo "bootstrap: creating $venv" >&2
  "$python" -m venv "${venv_flags[@]}" "$venv"
fi

reqs=("$root/requirements/core.txt" "$root/requirements/test.txt")
[[ $want_ros_wheels == 1 ]] && reqs+=("$root/requirements/ros-wheels.txt")
stamp="$venv/.radar_repr_ros.stamp"
hash=$(cat "${reqs[@]}" "$root/setup.py" | sha256sum | cut -d' ' -f1)
if [[ ! -f "$stamp" || "$(cat "$stamp")" != "$hash" ]]; then
  echo "bootstrap: installing pinned dependencies into $venv (first run takes a few minutes)" >&2
  req_args=()
  for r in "${reqs[@]}"; do req_args+=(-r "$r"); done
  # (the grep drops pip's notes about local index folders that this machine kind's pip.conf
  # names but that do not exist; pipefail keeps pip's exit status)
  "$venv/bin/python" -m pip install --disable-pip-version-check -q "${req_args[@]}" 2>&1 \
    | { grep -v "is ignored: it is neither a file nor a directory" || true; } >&2
  # Editable install: console scripts (radar-repr, the nodes) land in .venv/bin.
  "$venv/bin/python" -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e "$root" 2>&1 \
    | { grep -v "is ignored: it is neither a file nor a directory" || true; } >&2
  echo "$hash" > "$stamp"
fi
# The Foxglove test client (test/foxglove_client: @foxglove/ws-protocol under Node), pinned by
# its package-lock.json; without Node the client test skips and says so.
client="$root/test/foxglove_client"
if command -v npm >/dev/null 2>&1 && command -v node >/dev/null 2>&1; then
  node_stamp="$client/node_modules/.radar_repr_ros.stamp"
  node_hash=$(cat "$client/package-lock.json" "$client/package.json" | sha256sum | cut -d' ' -f1)
  if [[ ! -f "$node_stamp" || "$(cat "$node_stamp")" != "$node_hash" ]]; then
    echo "bootstrap: installing the Foxglove test client (npm ci in test/foxglove_client)" >&2
    (cd "$client" && npm ci --no-audit --no-fund --loglevel=error) >&2
    echo "$node_hash" > "$node_stamp"
  fi
else
  echo "bootstrap: no Node.js/npm: the Foxglove client test will skip (install Node.js >= 18)" >&2
fi
export PATH="$venv/bin:$PATH"
export MPLBACKEND=Agg
