#!/usr/bin/env bash
# Runs the cooperative pipeline (cooperative_pipeline.launch, no rviz) on a converted bag
# (dairv2x_to_bag output, SPD or DAIR-V2X-C) on a private ROS master, records its outputs, and
# scores the recording with evaluate_bag: frames planned, share cooperative, plans by kind (model,
# speed-limited, braking fallback),
# L2 and collisions, guidance rate and bits per second.
#
#   scripts/score_bag.sh --bag BAG [--out DIR] [--rate R] [--models DIR] [-- LAUNCH_ARGS...]
#
# --out (default /tmp/score_bag) receives pipeline.bag, roslaunch.out and evaluate_bag.json;
# LAUNCH_ARGS go to cooperative_pipeline.launch (e.g. loss:=0.5 latency:=0.2). Needs a build
# (scripts/setup.sh); run from the source tree or with install/setup.sh sourced.
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bag="" out=/tmp/score_bag rate=1.0 models=""
launch_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --bag) bag=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --rate) rate=$2; shift 2 ;;
    --models) models=$2; shift 2 ;;
    --) shift; launch_args=("$@"); break ;;
    -h | --help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "score_bag: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ -n "$bag" ] || { echo "score_bag: --bag BAG is required" >&2; exit 2; }
[ -f "$bag" ] || { echo "score_bag: $bag: no such bag" >&2; exit 2; }
bag=$(cd "$(dirname "$bag")" && pwd)/$(basename "$bag")
if ! command -v roslaunch > /dev/null || ! rospack find dh_vlm > /dev/null 2>&1; then
  set +u
  # shellcheck disable=SC1091
  source "$root/install/setup.sh"
  set -u
fi
mkdir -p "$out"
record=$out/pipeline.bag
rm -f "$record"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export ROS_MASTER_URI=http://127.0.0.1:$port ROS_IP=127.0.0.1 ROS_HOME=$out/ros_home
roslaunch -p "$port" dh_vlm cooperative_pipeline.launch bag:="$bag" rate:="$rate" models:="$models" rviz:=false \
  record:="$record" "${launch_args[@]}" > "$out/roslaunch.out" 2>&1 &
launch=$!
stop() {
  kill -INT "$launch" 2> /dev/null || true
  for _ in $(seq 150); do kill -0 "$launch" 2> /dev/null || return 0; sleep 0.1; done
  kill -TERM "$launch" 2> /dev/null || true
  wait "$launch" 2> /dev/null || true
}
trap stop EXIT
# The player appears after the models load (start_delay) and leaves at the bag's end.
for _ in $(seq 240); do
  rosnode list 2> /dev/null | grep -q '^/player$' && break
  kill -0 "$launch" 2> /dev/null || { echo "score_bag: the pipeline ended at start-up; see $out/roslaunch.out" >&2; exit 1; }
  sleep 0.5
done
# On a loaded host one `rosnode list` can time out: the player is gone after 3 misses in a row.
misses=0
while [ "$misses" -lt 3 ]; do
  if rosnode list 2> /dev/null | grep -q '^/player$'; then misses=0; else misses=$((misses + 1)); fi
  sleep 0.5
done
sleep 2
stop
trap - EXIT
[ -f "$record" ] || { echo "score_bag: no recording; see $out/roslaunch.out" >&2; exit 1; }
rosrun dh_vlm evaluate_bag --bag "$record" --truth "$bag" --json > "$out/evaluate_bag.json"
rosrun dh_vlm evaluate_bag --bag "$record" --truth "$bag"
echo "score_bag: recording $record, log $out/roslaunch.out, JSON $out/evaluate_bag.json"
