#!/usr/bin/env bash
# Builds the fuzz targets of tests/fuzz/ (clang + libFuzzer, AddressSanitizer and UBSan) into
# build-fuzz/ and runs each for SECONDS on its corpus; not part of CI's default run.
#
#   bash scripts/fuzz.sh [SECONDS] [TARGET ...]     # default 60 s each, every target
#
# Seeds: tests/fuzz/corpus/<target>/ (committed; scripts/fuzz_seeds.py writes them); new inputs
# the fuzzer finds go to build-fuzz/corpus/<target>/, crashes to build-fuzz/crashes/<target>/.
# Each target's executions and crashes are printed as one line (and appended to
# build-fuzz/fuzz.log), as docs/fuzzing.md records them. A crash becomes a regression test in
# tests/test_input_errors.cpp and its input a seed.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
SECONDS_EACH=${1:-60}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=(fuzz_model fuzz_request fuzz_measurement fuzz_request_msg)
if ! command -v clang++ >/dev/null || ! ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get -o DPkg::Lock::Timeout=300 install -y -q --no-install-recommends clang libclang-rt-dev
fi
B=$ROOT/build-fuzz
mkdir -p "$B"
CC=clang CXX=clang++ cmake -S . -B "$B" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFLEXINV_FUZZ=ON > "$B/cmake.log" 2>&1 ||
  { cat "$B/cmake.log"; exit 2; }
EXTRA=()
[[ " ${TARGETS[*]} " == *" fuzz_request_msg "* ]] && EXTRA=(fuzz_seed_msgs)
cmake --build "$B" -j2 --target "${TARGETS[@]}" "${EXTRA[@]}" > "$B/build.log" 2>&1 ||
  { tail -30 "$B/build.log"; exit 2; }
if [ ${#EXTRA[@]} -gt 0 ]; then
  mkdir -p tests/fuzz/corpus/fuzz_request_msg
  [ -n "$(ls -A tests/fuzz/corpus/fuzz_request_msg)" ] ||
    (cd tests/fuzz/corpus/fuzz_request && "$B/tests/fuzz/fuzz_seed_msgs" . ../fuzz_request_msg)
fi
status=0
for t in "${TARGETS[@]}"; do
  mkdir -p "$B/corpus/$t" "$B/crashes/$t"
  log="$B/$t.log"
  start=$(date +%s)
  # Run from a scratch directory: relative file names in fuzzed requests resolve there.
  (cd "$B" && ASAN_OPTIONS=detect_leaks=0:allocator_may_return_null=1 \
     UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
     "$B/tests/fuzz/$t" "$B/corpus/$t" "$ROOT/tests/fuzz/corpus/$t" \
       -max_total_time="$SECONDS_EACH" -timeout=20 -rss_limit_mb=2048 -max_len=65536 \
       -artifact_prefix="$B/crashes/$t/" -print_final_stats=1 > "$log" 2>&1) || status=1
  took=$(( $(date +%s) - start ))
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  crashes=$(find "$B/crashes/$t" -type f | wc -l)
  line="$(date -u +%FT%TZ) $t: ran ${took} s (of ${SECONDS_EACH}), $execs executions, $crashes crash file(s), corpus $(ls "$B/corpus/$t" | wc -l) new inputs"
  echo "$line" | tee -a "$B/fuzz.log"
  [ "$crashes" -eq 0 ] || { grep -m5 -A12 'ERROR:\|==ERROR\|runtime error' "$log" || true; }
done
exit $status
