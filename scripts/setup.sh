#!/usr/bin/env bash
# Installs every Debian package dh_vlm needs (only the missing ones) and builds the
# package with colcon in Release: the libraries, nodelets and tools the demo and users need.
# The test targets are built by scripts/test.sh (DH_VLM_BUILD_TESTS=1 here builds them too).
# Idempotent: a second run installs nothing and only lets colcon confirm the build is up to
# date. With ccache installed (it is in the list) rebuilds reuse earlier objects.
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

packages=(
  build-essential cmake pkg-config
  ros-base-dev catkin colcon python3-colcon-ros python3-catkin-pkg
  libnodeletlib-dev libnodelet-dev pluginlib-dev librviz-dev rviz
  libtf2-ros-dev libtf2-eigen-dev libtf2-geometry-msgs-dev libmessage-filters-dev
  librosbag-dev python3-rosbag python3-rostest python3-roslaunch rosbash
  ros-message-generation ros-message-runtime ros-visualization-msgs ros-nav-msgs
  libpcl-dev libpcl-ros-dev libopencv-dev libcv-bridge-dev libeigen3-dev
  libtorch-dev libopenblas0-pthread nlohmann-json3-dev libpcre2-dev libyaml-cpp-dev
  libgtest-dev googletest
  libicu-dev libcli11-dev libssl-dev
  libtopic-tools-dev libdynamic-reconfigure-config-init-mutex-dev python3-dynamic-reconfigure
  libdiagnostic-updater-dev
  # Python messages of our dependencies: rostopic echo / pub of the dh_vlm messages
  python3-geometry-msgs python3-sensor-msgs python3-nav-msgs python3-visualization-msgs python3-diagnostic-msgs
  python3-yaml  # test config_keys
  xvfb xauth imagemagick
  ccache
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}"
  sudo_cmd=()
  [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  "${sudo_cmd[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all Debian packages present"
fi

cd "$root"
jobs=${DH_VLM_JOBS:-$(nproc)}
test_args=(--catkin-skip-building-tests)
what="libraries, nodelets, tools"
if [ "${DH_VLM_BUILD_TESTS:-0}" = 1 ]; then
  test_args=()
  what="libraries, nodelets, tools and tests"
fi
# One cache for every checkout of the package (worktrees, a fresh clone beside an old one).
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$(dirname "$root")}
echo "setup: colcon build (Release, $jobs jobs: $what)"
MAKEFLAGS="-j$jobs" colcon build --base-paths "$root" "${test_args[@]}" \
  --cmake-args -DCMAKE_BUILD_TYPE=Release -DCATKIN_ENABLE_TESTING=ON \
  --event-handlers console_direct+ ${DH_VLM_COLCON_ARGS:-}
echo "setup: done; source $root/install/setup.sh (with set +u) to use rosrun dh_vlm ..."
