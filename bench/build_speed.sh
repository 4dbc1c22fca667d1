#!/usr/bin/env bash
# Portable (default) against native (STAR_NATIVE=ON, -march=native) builds of star._core:
# builds both wheels, installs each into a throwaway venv that borrows this environment's
# other packages, and runs bench/bench_inference.py --quick in each, one after the other.
#   bash bench/build_speed.sh            (from the repo root, in the project's venv)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
SP=$($PY -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
for kind in portable native; do
  extra=()
  [ $kind = native ] && extra=(-C cmake.define.STAR_NATIVE=ON)
  $PY -m pip wheel . --no-deps --no-build-isolation -q -w "$TMP/w-$kind" \
    -C build-dir="build/speed-$kind" "${extra[@]}"
  $PY -m venv "$TMP/v-$kind"
  site=$("$TMP/v-$kind/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
  echo "$SP" > "$site/zz-borrow.pth"  # numpy, torch, ... from this environment
  "$TMP/v-$kind/bin/pip" install -q --no-deps "$TMP"/w-$kind/*.whl
done
for kind in portable native; do
  echo "=== $kind build"
  (cd "$TMP" && "$TMP/v-$kind/bin/python" "$OLDPWD/bench/bench_inference.py" --quick)
done
