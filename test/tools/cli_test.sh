#!/bin/sh
# cli_test.sh: the command-line contract of one tool (src/tools/cli.h): `--help` exits 0 and
# lists every flag; an unknown flag and a malformed value each give a non-zero exit (not a
# crash) and a message naming the flag. ARGS is a complete command line (keep it quick to
# run): the unknown flag is added to it, so a tool that ignored the flag would run and fail
# the test, and the malformed value replaces that flag's value in it (or is added).
#
#   cli_test.sh TOOL FLAGS FLAG... MALFORMED FLAG VALUE [ARGS ARG...]
#
# %TMP% in ARGS and VALUE becomes a fresh temporary folder. Registered per tool by
# dh_vlm_cli_test() in CMakeLists.txt.
set -u

tool=$1
shift
name=$(basename "$tool")
flags=""
malformed=""
args=""
section=""
for word in "$@"; do
  case $word in
    FLAGS | MALFORMED | ARGS) section=$word ;;
    *)
      case $section in
        FLAGS) flags="$flags $word" ;;
        MALFORMED) malformed="$malformed $word" ;;
        ARGS) args="$args $word" ;;
        *)
          echo "cli_test: '$word' before FLAGS/MALFORMED/ARGS" >&2
          exit 2
          ;;
      esac
      ;;
  esac
done
# shellcheck disable=SC2086 # word lists on purpose: no argument here contains spaces
set -- $malformed
if [ $# -ne 2 ] || [ -z "$flags" ]; then
  echo "cli_test: usage: cli_test.sh TOOL FLAGS FLAG... MALFORMED FLAG VALUE [ARGS ARG...]" >&2
  exit 2
fi
bad_flag=$1
bad_value=$2

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
args=$(echo "$args" | sed "s|%TMP%|$tmp|g")
bad_value=$(echo "$bad_value" | sed "s|%TMP%|$tmp|g")
failures=0
fail() {
  echo "FAIL $name: $*" >&2
  failures=$((failures + 1))
}

# Runs the tool with a time limit (a tool that ignored the wrong flag might start real work);
# sets rc and out (stdout and stderr together).
run() {
  out=$(timeout 120 "$tool" "$@" 2>&1)
  rc=$?
}

run --help
[ "$rc" -eq 0 ] || fail "--help exited $rc"
for flag in $flags; do
  echo "$out" | grep -q -w -e "$flag" || fail "--help does not list $flag"
done

# Refused: non-zero, yet an ordinary exit (not a signal, not the time limit).
check_refused() {
  what=$1
  flag=$2
  if [ "$rc" -eq 0 ]; then
    fail "$what: accepted (exit 0)"
  elif [ "$rc" -ge 124 ]; then
    fail "$what: exit $rc (crash or time limit)"
  fi
  echo "$out" | grep -q -e "$flag" || fail "$what: message does not name $flag: $out"
}

# shellcheck disable=SC2086
run $args --no-such-flag
check_refused "unknown flag" --no-such-flag

# The malformed value replaces the flag's value in ARGS, or is added when ARGS lacks the flag.
malformed_args=""
replaced=0
skip=0
for word in $args; do
  if [ "$skip" -eq 1 ]; then
    skip=0
  elif [ "$word" = "$bad_flag" ]; then
    malformed_args="$malformed_args $bad_flag $bad_value"
    replaced=1
    skip=1
  else
    malformed_args="$malformed_args $word"
  fi
done
[ "$replaced" -eq 1 ] || malformed_args="$malformed_args $bad_flag $bad_value"
# shellcheck disable=SC2086
run $malformed_args
check_refused "malformed $bad_flag $bad_value" "$bad_flag"

if [ "$failures" -ne 0 ]; then
  exit 1
fi
echo "ok $name: --help lists$flags; unknown and malformed flags refused"
