#!/usr/bin/env bash
# Build the ocean_current_msgs interfaces (msg_defs/) with plain CMake straight into a venv that
# holds ROS 2 Jazzy from its PyPI wheels. Usage: scripts/build_interfaces.sh VENV
#
# Two pitfalls of the PyPI wheels are handled here:
#  1. their exported CMake files name the Python headers of the machine that built the wheels
#     (/opt/python/cp3XX-cp3XX/include/python3.XX and numpy's include under it): they are
#     pointed at this venv's Python and numpy before the build (idempotent);
#  2. rosidl finds its typesupports through the ament index, so AMENT_PREFIX_PATH must hold the
#     venv prefix.
set -euo pipefail
venv=$(cd "${1:?usage: build_interfaces.sh VENV}" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
py="$venv/bin/python"
pyinc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
npinc=$("$py" -c 'import numpy; print(numpy.get_include())')
tag=$("$py" -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')
ver=$("$py" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
built="/opt/python/$tag-$tag"
# (grep finds nothing once they are patched: that is fine, hence the `|| true`.)
{ grep -rlF "$built" "$venv/share" --include='*.cmake' 2>/dev/null || true; } | while read -r f; do
  sed -i "s#$built/lib/python$ver/site-packages/numpy/_core/include#$npinc#g; s#$built/include/python$ver#$pyinc#g" "$f"
done
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
build="$venv/build/ocean_current_msgs"
mkdir -p "$build"
cmake -S "$here/msg_defs/ocean_current_msgs" -B "$build" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$py" \
  -DBUILD_TESTING=OFF > "$build/configure.log" 2>&1 || { tail -n 40 "$build/configure.log"; exit 1; }
cmake --build "$build" -j 2 > "$build/build.log" 2>&1 || { tail -n 40 "$build/build.log"; exit 1; }
cmake --install "$build" > "$build/install.log" 2>&1 || { tail -n 40 "$build/install.log"; exit 1; }
"$py" -c 'from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch' \
  || { echo "ocean_current_msgs built but does not import" >&2; exit 1; }
echo "ocean_current_msgs built into $venv"
