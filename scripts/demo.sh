#!/usr/bin/env bash
# The dh_vlm demo on shipped defaults: builds if needed, generates a synthetic V2X-Seq-SPD
# sequence (synthesize_spd: a pedestrian steps out behind a bus that hides it from the
# vehicle), converts it to a bag with dairv2x_to_bag and runs the whole cooperative pipeline on
# it (cooperative_pipeline.launch: both sides' perception, query fusion over the V2X channel,
# the infrastructure and ego models, the planner) with the shipped models, shown in rviz.
# Everything lands in out/demo/.
#
#   scripts/demo.sh              interactive: rviz opens, the bag loops; close rviz to end
#   scripts/demo.sh --headless   no display needed: runs under xvfb-run, plays the bag once,
#                                saves out/demo/rviz.png once trajectory and activation map are
#                                shown, records the outputs and prints a summary (frames
#                                planned, share cooperative, L2 and collisions via evaluate_bag,
#                                guidance bits per second)
#   options: --models DIR (a folder with infra-tiny/ and ego-tiny/; default the shipped
#            models/), --rate R (rosbag play rate, default 1), --frames N (default 80)
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

headless=0
frames=80
rate=1
models=""
while [ $# -gt 0 ]; do
  case "$1" in
    --headless) headless=1 ;;
    --models)
      models=${2:?--models needs a folder}
      shift
      ;;
    --rate)
      rate=${2:?--rate needs a number}
      shift
      ;;
    --frames)
      frames=${2:?--frames needs a number}
      shift
      ;;
    -h | --help)
      sed -n '2,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "demo: unknown argument '$1' (try --help)" >&2
      exit 2
      ;;
  esac
  shift
done
if [ -n "$models" ]; then
  models=$(cd "$models" && pwd)
  for m in infra-tiny ego-tiny; do
    [ -f "$models/$m/dhvlm.yaml" ] || {
      echo "demo: $models/$m is not a model folder" >&2
      exit 2
    }
  done
fi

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
  echo "demo: running the cooperative pipeline on $bag in rviz (looping; close rviz to end)"
  roslaunch dh_vlm cooperative_pipeline.launch bag:="$bag" loop:=true rate:="$rate" models:="$models"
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
record=$out/pipeline.bag
rm -f "$shot" "$record"

export bag shot port record rate models
# Software GL under Xvfb has been seen to crash rviz at start-up once in a while: one retry.
headless_run() {
  xvfb-run -a -s "-screen 0 1280x800x24" bash -c '
  set -u
  roslaunch -p "$port" dh_vlm cooperative_pipeline.launch bag:="$bag" rate:="$rate" models:="$models" \
    record:="$record" > "$ROS_HOME/roslaunch.out" 2>&1 &
  launch=$!
  stop() {
    kill -INT "$launch" 2> /dev/null
    for _ in $(seq 150); do kill -0 "$launch" 2> /dev/null || return 0; sleep 0.1; done
    kill -TERM "$launch" 2> /dev/null
    wait "$launch" 2> /dev/null
  }
  # rviz shows trajectory and activation map once it subscribes to both and the first frames
  # are planned; wait for the subscriptions, then for planned frames.
  shown=0
  for _ in $(seq 240); do
    if ! kill -0 "$launch" 2> /dev/null; then break; fi
    if rostopic info /vehicle/planning/markers 2> /dev/null | grep -q "/rviz" &&
      rostopic info /vehicle/activation_map 2> /dev/null | grep -q "/rviz"; then
      shown=1
      break
    fi
    sleep 0.5
  done
  if [ "$shown" -eq 0 ]; then
    echo "demo: rviz did not subscribe to the planning markers and activation map; see $ROS_HOME/roslaunch.out" >&2
    stop
    exit 1
  fi
  timeout 60 rostopic echo -n 3 /vehicle/trajectory/header > /dev/null 2>&1 || true
  sleep 3
  # rviz is a required node: when it crashes (software GL) roslaunch takes the whole pipeline
  # down with it, recording included, and this try has failed.
  if ! kill -0 "$launch" 2> /dev/null; then
    echo "demo: the pipeline ended early (a required node died); see $ROS_HOME/roslaunch.out" >&2
    exit 1
  fi
  import -window root "$shot"
  rc=$?
  # Let the bag play to its end (the player exits), then stop the pipeline.
  for _ in $(seq 600); do
    rosnode list 2> /dev/null | grep -q "^/player$" || break
    sleep 0.5
  done
  sleep 2
  alive=1
  kill -0 "$launch" 2> /dev/null || alive=0
  stop
  if [ "$alive" -eq 0 ] || [ ! -f "$record" ]; then
    echo "demo: the pipeline ended before the bag did, or left no recording; see $ROS_HOME/roslaunch.out" >&2
    exit 1
  fi
  exit $rc
'
}
if ! headless_run; then
  echo "demo: retrying once" >&2
  headless_run
fi
echo "demo: bag:        $bag"
echo "demo: screenshot: $shot"
echo "demo: recording:  $record"
echo "demo: summary (evaluate_bag: frames planned, share cooperative, L2 and collisions, guidance bit/s):"
rosrun dh_vlm evaluate_bag --bag "$record" --truth "$bag"
