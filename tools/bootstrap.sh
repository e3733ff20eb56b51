#!/usr/bin/env bash
# Bring a bare machine (Debian 12, Python 3.11) to a working ROS 2 Jazzy + scientific Python venv in .venv.
# Idempotent: a hash of the lock files and the mode is kept in .venv/.planer-bootstrap; when it matches,
# nothing is installed again. With ROS_DISTRO=jazzy sourced, the system ROS is used and only the
# scientific stack goes into the venv (with --system-site-packages so rclpy stays visible).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$root/.venv"
stamp="$venv/.planer-bootstrap"
python=${PLANER_PYTHON:-python3}

if [ "${ROS_DISTRO:-}" = jazzy ]; then mode=ros-install; locks=("$root/tools/requirements-sci.lock")
else mode=wheels; locks=("$root/tools/requirements-ros.lock" "$root/tools/requirements-sci.lock"); fi
want="$mode $venv $(cat "${locks[@]}" "$root/tools/bootstrap.sh" | sha256sum | cut -d' ' -f1)"

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then exit 0; fi

if ! "$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  echo "bootstrap: $python is not Python 3.11 (the ROS 2 Jazzy wheels are cp311 only); set PLANER_PYTHON" >&2
  exit 2
fi
echo "bootstrap: setting up $venv ($mode)" >&2
if [ -f "$stamp" ] && [ "$(cut -d' ' -f2 "$stamp")" != "$venv" ]; then
  rm -rf "$venv"   # a venv moved with its checkout points at the old path: make it anew
fi
if [ ! -x "$venv/bin/python" ]; then
  if [ "$mode" = ros-install ]; then "$python" -m venv --system-site-packages "$venv"; else "$python" -m venv "$venv"; fi
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${locks[@]/#/-r}"

if [ "$mode" = wheels ]; then
  # Fix-up 2 of shared/notes/ros2-on-this-machine.md: the wheels' CMake exports name the wheel build
  # machine's Python include and site-packages; point them at this machine's (idempotent).
  py_include=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  grep -rlF '/opt/python/cp311-cp311/' "$venv/share" 2>/dev/null | while read -r f; do
    sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$py_include#g" \
           -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages#$site#g" "$f"
  done
fi
echo "$want" > "$stamp"
echo "bootstrap: done" >&2
