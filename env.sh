# Source me: `source env.sh` gives a shell with the project's venv, the built workspace and every
# project command (planer-surface, planer-echo, node executables ...) on PATH.
# DDS stays on loopback unless you already chose otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE).
_planer_root=$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
if [ -f "$_planer_root/.venv/bin/activate" ]; then
  # shellcheck disable=SC1091
  . "$_planer_root/.venv/bin/activate"
  if [ "${ROS_DISTRO:-}" != jazzy ]; then
    # Fix-up 1: the wheels' ament/CMake packages live in the venv prefix.
    case ":${AMENT_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}";; esac
    case ":${CMAKE_PREFIX_PATH:-}:" in *":$VIRTUAL_ENV:"*) ;; *) export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}";; esac
    export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  fi
else
  echo "env.sh: no .venv yet; run 'make build' first" >&2
fi
if [ -f "$_planer_root/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  . "$_planer_root/install/setup.bash"
  for _planer_bin in "$_planer_root"/install/*/lib/*/; do
    case "$_planer_bin" in */python3*) continue;; esac
    case ":$PATH:" in *":${_planer_bin%/}:"*) ;; *) PATH="${_planer_bin%/}:$PATH";; esac
  done
  export PATH
  unset _planer_bin
fi
unset _planer_root
