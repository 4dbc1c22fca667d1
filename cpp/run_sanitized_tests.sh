#!/usr/bin/env bash
# STAR's C++ core tests, example and find_package consumer (tests/test_cpp_core.py),
# built with AddressSanitizer + UBSan and warnings as errors. Any sanitizer report
# aborts the test that triggers it, so a clean run ends with every test passed.
#
#   bash cpp/run_sanitized_tests.sh          # PYTHON=..., STAR_JOBS=2 optional
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=cpp/find_python.sh
. "$root/cpp/find_python.sh"

export STAR_CMAKE_FLAGS="-DCMAKE_BUILD_TYPE=RelWithDebInfo -DSTAR_SANITIZE=ON -DSTAR_WERROR=ON"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
unset STAR_SKIP_CMAKE_TESTS
cd "$root"
"$py" -m pytest -q -p no:cacheprovider tests/test_cpp_core.py
echo "run_sanitized_tests.sh: all tests passed under AddressSanitizer + UBSan, -Werror"
