#!/usr/bin/env bash
# The AArch64 (NEON) kernels, tested on an x86-64 machine: the C++ core tests and
# cpp/tests/test_cross.cpp cross-compiled with the distribution's aarch64 compiler
# (apt-get install g++-aarch64-linux-gnu qemu-user) and run under qemu-aarch64; every
# kernel's output hashes there must equal the x86-64 ones. Speed on ARM is not
# measurable this way (qemu emulates), only results.
#
#   bash cpp/run_aarch64_tests.sh          # PYTHON=... optional (for Eigen's headers)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=cpp/find_python.sh
. "$root/cpp/find_python.sh"
cxx="${AARCH64_CXX:-aarch64-linux-gnu-g++}"
qemu="${QEMU_AARCH64:-qemu-aarch64}"
sysroot="${AARCH64_SYSROOT:-/usr/aarch64-linux-gnu}"
eigen="$("$py" -c 'import sys, pathlib; print(next(str(pathlib.Path(p) / "cmeel.prefix/include/eigen3") for p in sys.path if (pathlib.Path(p) / "cmeel.prefix/include/eigen3").is_dir()))')"
out="$(mktemp -d "${TMPDIR:-/tmp}/star-aarch64.XXXXXX")"
trap 'rm -rf "$out"' EXIT
flags=(-std=c++17 -O2 -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Werror
       -I "$root/cpp/include" -isystem "$eigen")
"$cxx" "${flags[@]}" "$root/cpp/tests/test_core.cpp" -o "$out/core_arm" &
"$cxx" "${flags[@]}" "$root/cpp/tests/test_cross.cpp" -o "$out/cross_arm" &
"${CXX:-g++}" "${flags[@]}" "$root/cpp/tests/test_cross.cpp" -o "$out/cross_x86"
wait
"$qemu" -L "$sysroot" "$out/core_arm"
"$out/cross_x86" >"$out/x86.txt"
"$qemu" -L "$sysroot" "$out/cross_arm" >"$out/arm.txt"
grep -q " neon " "$out/arm.txt" || { echo "no neon kernel ran under qemu"; exit 1; }
# one hash per network, whichever kernel and machine computed it
bad="$(cat "$out/x86.txt" "$out/arm.txt" | awk '{print $2, $4}' | sort -u | awk '{print $1}' | uniq -d)"
if [ -n "$bad" ]; then
  echo "networks whose outputs differ between kernels or machines: $bad"
  paste "$out/x86.txt" "$out/arm.txt"
  exit 1
fi
echo "run_aarch64_tests.sh: $(wc -l <"$out/arm.txt") aarch64 and $(wc -l <"$out/x86.txt") x86-64 results agree"
