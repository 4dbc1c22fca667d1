#!/usr/bin/env bash
# Build the star._core extension itself with AddressSanitizer + UBSan into a temporary
# folder and run the Python tests that drive the bindings against it (the C++ tests
# under sanitizers are cpp/run_sanitized_tests.sh). A sanitizer report aborts the
# process, so a clean run ends with every test passed.
#
#   bash cpp/run_sanitized_python.sh          # PYTHON=..., STAR_JOBS=2 optional
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="$(mktemp -d "${TMPDIR:-/tmp}/star-sanitized-py.XXXXXX")"
trap 'rm -rf "$build"' EXIT
# shellcheck source=cpp/find_python.sh
. "$root/cpp/find_python.sh"

cmake -S "$root" -B "$build" \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSTAR_SANITIZE=ON -DSTAR_BUILD_TESTS=OFF -DSTAR_BUILD_PYTHON=ON \
  -Dpybind11_DIR="$("$py" -m pybind11 --cmakedir)" \
  -DPython_EXECUTABLE="$py" >"$build/configure.log" 2>&1 || { cat "$build/configure.log"; exit 1; }
cmake --build "$build" -j "${STAR_JOBS:-2}" --target _core

# A package folder: the sources (symlinks, so star.paths finds models/ in the source tree)
# beside the sanitized extension; it comes first on sys.path.
pkg="$build/pkg/star"
mkdir -p "$pkg"
ln -s "$root"/python/star/*.py "$pkg"/
for sub in "$root"/python/star/*/__init__.py; do ln -s "$(dirname "$sub")" "$pkg"/; done
cp "$build"/_core*.so "$pkg"/

export LD_PRELOAD="$(gcc -print-file-name=libasan.so) $(gcc -print-file-name=libubsan.so)"
# Python's own allocations are not freed at exit: leak reports would be noise here.
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=1:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
# -S: no site module, so no .pth file runs (an editable install's import hook would
# otherwise find the unsanitized star first); site-packages come after the package folder.
site="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
export PYTHONPATH="$build/pkg:$site"
"$py" -S -c "import star._core as c; assert c.__file__.startswith('$build'), c.__file__"
cd "$root"
# -k "not matches_torch": the fp32 cross-check against torch checks torch's numerics too,
# and under the preloaded sanitizer those once moved (tests/test_core_networks.py says
# how); the extension's own results are checked against NumPy in the same files.
"$py" -S -m pytest -q -p no:cacheprovider -k "not matches_torch" tests/test_core_fuzz.py \
  tests/test_core_networks.py tests/test_quantize.py tests/test_accelerator.py \
  tests/test_selector.py
echo "run_sanitized_python.sh: the bindings' tests passed under AddressSanitizer + UBSan"
