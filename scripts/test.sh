#!/usr/bin/env bash
# Builds dh_vlm and runs every test (core gtests, rostests, launch file checks).
# Exits non-zero on any build error or test failure.
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

# The set-up builds what the demo needs; the test targets are built here.
DH_VLM_BUILD_TESTS=1 "$root/scripts/setup.sh"

rm -rf "$root/build/dh_vlm/test_results"
set +e
colcon test --base-paths "$root" --event-handlers console_direct+ --ctest-args --output-on-failure --timeout 900
test_rc=$?
set -e
summary=$(colcon test-result --all --verbose 2>&1) && result_rc=0 || result_rc=$?
echo "$summary"

# Per-file result lines ("FILE: N tests, E errors, F failures, S skipped") of our
# test_results (ctest's own Test.xml repeats them) -> one plain closing line.
read -r total errors failures skipped < <(echo "$summary" | grep -E '/test_results/.*: [0-9]+ tests?, ' |
  sed -E 's/.*: ([0-9]+) tests?, ([0-9]+) errors?, ([0-9]+) failures?, ([0-9]+) skipped.*/\1 \2 \3 \4/' |
  awk '{t+=$1; e+=$2; f+=$3; s+=$4} END {print t+0, e+0, f+0, s+0}')
if [ "$total" -eq 0 ]; then
  echo "test: no test results found"
  exit 1
fi
failed=$((errors + failures))
passed=$((total - failed - skipped))
echo "tests: $passed passed, $failed failed, $skipped skipped"
if [ "$test_rc" -ne 0 ] || [ "$result_rc" -ne 0 ] || [ "$failed" -ne 0 ]; then
  exit 1
fi
