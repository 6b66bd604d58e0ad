#!/usr/bin/env bash
# Fuzzes dh_vlm's readers (issue #15): builds the libFuzzer targets of fuzz/ with clang,
# AddressSanitizer and UndefinedBehaviorSanitizer in their own folder (build-fuzz/, not part of
# the catkin build nor of CI) and runs each named target (all by default) for N minutes, one
# after the other on one core, then prints per target: executions, coverage (libFuzzer's cov and
# ft), corpus size and any crash, leak, timeout or out-of-memory input with its file.
#
#   scripts/fuzz.sh [--minutes N] [--build-only] [TARGET...]     (N may be fractional; default 10)
#
# Targets: fuzz/TARGET_fuzz.cpp (data_pcd, data_calib, ..., nn_safetensors). Each starts from
# fuzz/seeds/TARGET (scripts/fuzz_seeds.py) plus the growing corpus build-fuzz/corpus/TARGET,
# with the dictionary fuzz/dicts/TARGET.dict (JSON targets also fuzz/dicts/json.dict). Findings
# land in build-fuzz/findings/TARGET/; once fixed, copy the input to
# test/data/fuzz_regressions/TARGET/ (test/core/LIB_fuzz_regressions_test.cpp runs it).
# Needs clang and libFuzzer (Debian: clang, libclang-rt-14-dev or libfuzzer-14-dev).
# DH_VLM_FUZZ_TIMEOUT: seconds per input before a hang is reported (default 10).
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${DH_VLM_FUZZ_BUILD:-$root/build-fuzz}

minutes=10
build_only=0
targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes=${2:?--minutes needs a value}; shift 2 ;;
    --build-only) build_only=1; shift ;;
    -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
if ! [[ "$minutes" =~ ^[0-9]+([.][0-9]+)?$ ]]; then
  echo "fuzz.sh: --minutes expects a number, got '$minutes'" >&2
  exit 2
fi
all=()
for f in "$root"/fuzz/*_fuzz.cpp; do
  n=$(basename "$f" _fuzz.cpp)
  all+=("$n")
done
[ ${#targets[@]} -gt 0 ] || targets=("${all[@]}")
for t in "${targets[@]}"; do
  if [ ! -f "$root/fuzz/${t}_fuzz.cpp" ]; then
    echo "fuzz.sh: unknown target '$t' (targets: ${all[*]})" >&2
    exit 2
  fi
done
for tool in clang clang++; do
  command -v $tool >/dev/null || { echo "fuzz.sh: $tool not found (apt-get install clang libfuzzer-14-dev)" >&2; exit 1; }
done

jobs=${DH_VLM_JOBS:-1}
if [ ! -f "$build/CMakeCache.txt" ]; then
  cmake -S "$root/fuzz" -B "$build" -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ >/dev/null
fi
cmake --build "$build" -j"$jobs" --target $(printf '%s_fuzz ' "${targets[@]}")
[ $build_only -eq 0 ] || exit 0

seconds=$(awk -v m="$minutes" 'BEGIN { s = int(m * 60 + 0.5); print (s < 1 ? 1 : s) }')
# Scratch files of the entry points (fuzz/fuzz_scratch.h) in memory where possible.
if [ -z "${TMPDIR:-}" ] && [ -d /dev/shm ] && [ -w /dev/shm ]; then
  export TMPDIR=/dev/shm
fi
summary=()
status=0
for t in "${targets[@]}"; do
  corpus=$build/corpus/$t
  findings=$build/findings/$t
  log=$build/logs/$t.log
  mkdir -p "$corpus" "$findings" "$(dirname "$log")"
  dict=$build/dicts/$t.dict
  mkdir -p "$(dirname "$dict")"
  : >"$dict"
  case "$t" in data_pcd | text_tokenizer_encode | nn_safetensors) ;; *) cat "$root/fuzz/dicts/json.dict" >>"$dict" ;; esac
  [ ! -f "$root/fuzz/dicts/$t.dict" ] || cat "$root/fuzz/dicts/$t.dict" >>"$dict"
  seeds=()
  [ ! -d "$root/fuzz/seeds/$t" ] || seeds+=("$root/fuzz/seeds/$t")
  echo "fuzz.sh: $t for ${seconds}s (log $log)"
  started=$SECONDS
  set +e
  # -rss_limit_mb / -malloc_limit_mb: an input that makes a reader allocate what a header claims
  # is a finding. -timeout (DH_VLM_FUZZ_TIMEOUT, s): a hang is one too; on a host that pauses
  # processes, replay a timeout input (build-fuzz/TARGET_fuzz -runs=100 FILE) before believing it.
  "$build/${t}_fuzz" -max_total_time="$seconds" -timeout="${DH_VLM_FUZZ_TIMEOUT:-10}" -rss_limit_mb=2048 -malloc_limit_mb=1024 \
    -max_len=65536 -print_final_stats=1 -artifact_prefix="$findings/" -dict="$dict" \
    "$corpus" "${seeds[@]}" >"$log" 2>&1
  rc=$?
  set -e
  ran=$(awk -v s=$((SECONDS - started)) 'BEGIN { printf "%.1f", s / 60 }')
  # libFuzzer's last status line: "#RUNS ... cov: C ft: F corp: N/SIZE ..."
  last=$(grep -E '^#[0-9]+' "$log" | tail -1 || true)
  execs=$(grep -E '^stat::number_of_executed_units:' "$log" | awk '{print $2}' || true)
  cov=$(sed -nE 's/.* cov: ([0-9]+).*/\1/p' <<<"$last")
  ft=$(sed -nE 's/.* ft: ([0-9]+).*/\1/p' <<<"$last")
  corp=$(sed -nE 's/.* corp: ([0-9]+\/[0-9a-zA-Z]+).*/\1/p' <<<"$last")
  found=$(find "$findings" -type f -newer "$dict" | sort)
  if [ $rc -ne 0 ] || [ -n "$found" ]; then
    status=1
    result="FINDING (exit $rc)"
    grep -E 'ERROR: (AddressSanitizer|libFuzzer|LeakSanitizer)|runtime error|dh_vlm fuzz|Test unit written' "$log" |
      head -5 | sed 's/^/    /'
  else
    result="ok"
  fi
  line=$(printf '%-22s %6.1f min  execs %-10s cov %-6s ft %-7s corpus %-12s %s' "$t" "$ran" "${execs:-?}" \
    "${cov:-?}" "${ft:-?}" "${corp:-?}" "$result")
  echo "$line"
  summary+=("$line")
  for f in $found; do
    summary+=("    input: $f")
  done
done
echo
echo "fuzz.sh: summary"
printf '%s\n' "${summary[@]}"
exit $status
