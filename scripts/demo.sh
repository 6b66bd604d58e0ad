#!/usr/bin/env bash
# The dh_vlm demo on shipped defaults: builds if needed, generates a synthetic V2X-Seq-SPD
# sequence (synthesize_spd: a pedestrian steps out behind a bus that hides it from the
# vehicle), converts it to a bag with dairv2x_to_bag and plays it in rviz
# (play_dairv2x.launch) with the perception front end on both sides and the V2X query
# fusion running on it (perception:=true). Everything lands in out/demo/.
#
#   scripts/demo.sh              interactive: rviz opens, the bag loops; close rviz to end
#   scripts/demo.sh --headless   no display needed: runs under xvfb-run, waits until rviz shows
#                                the clouds, saves out/demo/rviz.png and shuts down cleanly
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

headless=0
frames=60
for arg in "$@"; do
  case "$arg" in
    --headless) headless=1 ;;
    -h | --help)
      sed -n '2,10p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "demo: unknown argument '$arg' (try --help)" >&2
      exit 2
      ;;
  esac
done

# ---------------------------------------------------------------- build when missing or stale
# The stamp is touched after each successful setup here; colcon leaves unchanged install files
# with their old times, so they cannot tell whether the sources moved on.
stamp=install/.dh_vlm_demo_stamp
if [ ! -f install/setup.sh ] || [ ! -f "$stamp" ] ||
  [ -n "$(find CMakeLists.txt package.xml include src msg launch rviz scripts -newer "$stamp" -print -quit 2>/dev/null)" ]; then
  echo "demo: install/ is missing or older than the sources: running scripts/setup.sh"
  "$root/scripts/setup.sh"
  touch "$stamp"
fi
set +u
# shellcheck disable=SC1091
source "$root/install/setup.sh"
set -u

out=$root/out/demo
mkdir -p "$out"
export ROS_HOME=$out/ros_home # roslaunch logs stay with the demo

# ---------------------------------------------------------------- data -> bag
echo "demo: generating a $frames-frame synthetic V2X-Seq-SPD sequence into $out/spd"
rm -rf "$out/spd" "$out/bags"
rosrun dh_vlm synthesize_spd --out "$out/spd" --sequences 1 --frames "$frames" --seed 7 \
  --scenario occluded_pedestrian
echo "demo: converting it to a bag"
rosrun dh_vlm dairv2x_to_bag --root "$out/spd" --format spd --all --out "$out/bags"
bag=$(find "$out/bags" -name '*.bag' | sort | head -n 1)
[ -n "$bag" ] || {
  echo "demo: no bag was written" >&2
  exit 1
}

if [ "$headless" -eq 0 ]; then
  echo "demo: playing $bag in rviz (looping; close rviz to end)"
  roslaunch dh_vlm play_dairv2x.launch bag:="$bag" loop:=true perception:=true
  echo "demo: bag: $bag"
  exit 0
fi

# ---------------------------------------------------------------- headless: Xvfb + screenshot
for tool in xvfb-run import; do
  command -v "$tool" > /dev/null || {
    echo "demo: --headless needs $tool (packages xvfb, imagemagick; scripts/setup.sh installs them)" >&2
    exit 1
  }
done
# A private ROS master on a free port, so that the demo neither joins nor disturbs another one.
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export ROS_MASTER_URI=http://127.0.0.1:$port
export ROS_IP=127.0.0.1
export LIBGL_ALWAYS_SOFTWARE=1 # Xvfb has no GPU: Mesa's software renderer
shot=$out/rviz.png
rm -f "$shot"

export bag shot port
# Software GL under Xvfb has been seen to crash rviz at start-up once in a while: one retry.
headless_run() {
  xvfb-run -a -s "-screen 0 1280x800x24" bash -c '
  set -u
  roslaunch -p "$port" dh_vlm play_dairv2x.launch bag:="$bag" loop:=true rate:=0.5 perception:=true > "$ROS_HOME/roslaunch.out" 2>&1 &
  launch=$!
  stop() {
    kill -INT "$launch" 2> /dev/null
    for _ in $(seq 150); do kill -0 "$launch" 2> /dev/null || return 0; sleep 0.1; done
    kill -TERM "$launch" 2> /dev/null
    wait "$launch" 2> /dev/null
  }
  # rviz shows the clouds once it subscribes to both and the tf tree is in (a few seconds of
  # playback); wait for the subscriptions, then for the rendering.
  shown=0
  for _ in $(seq 120); do
    if ! kill -0 "$launch" 2> /dev/null; then break; fi
    if rostopic info /vehicle/lidar/points 2> /dev/null | grep -q "/rviz" &&
      rostopic info /infrastructure/lidar/points 2> /dev/null | grep -q "/rviz"; then
      shown=1
      break
    fi
    sleep 0.5
  done
  if [ "$shown" -eq 0 ]; then
    echo "demo: rviz did not subscribe to the clouds; see $ROS_HOME/roslaunch.out" >&2
    stop
    exit 1
  fi
  # A few more seconds for the first tracks to be confirmed and fused.
  sleep 8
  import -window root "$shot"
  rc=$?
  stop
  exit $rc
'
}
if ! headless_run; then
  echo "demo: retrying once" >&2
  headless_run
fi
echo "demo: bag:        $bag"
echo "demo: screenshot: $shot"
