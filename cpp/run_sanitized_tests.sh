#!/usr/bin/env bash
# Build STAR's C++ core tests and example with AddressSanitizer + UBSan
# (-DSTAR_SANITIZE=ON) into a temporary folder and run them with ctest.
# Any sanitizer report aborts the test that triggers it, so a clean run ends
# with every test passed.
#
#   bash cpp/run_sanitized_tests.sh          # PYTHON=..., STAR_JOBS=2 optional
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="$(mktemp -d "${TMPDIR:-/tmp}/star-sanitized.XXXXXX")"
trap 'rm -rf "$build"' EXIT
# shellcheck source=cpp/find_python.sh
. "$root/cpp/find_python.sh"

cmake -S "$root" -B "$build" \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSTAR_SANITIZE=ON -DSTAR_BUILD_TESTS=ON -DSTAR_BUILD_PYTHON=OFF \
  -DPython_EXECUTABLE="$py" >"$build/configure.log" 2>&1 || { cat "$build/configure.log"; exit 1; }
cmake --build "$build" -j "${STAR_JOBS:-2}"

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
ctest --test-dir "$build" --output-on-failure
echo "run_sanitized_tests.sh: all tests passed under AddressSanitizer + UBSan"
