#!/usr/bin/env bash
# How far the batched int16 kernel could go on this CPU: int16 / fp32 for the kernel as it
# is and for three timing-only variants of a copy of the headers (their results are not
# exact, as the "exact" column shows): no tanh, one chunk per layer (no running-sum
# updates), both. Three interleaved rounds. docs/fixed_point.md quotes it.
#   bash experiments/kernels/int16_bounds.sh      (from the repo root, in the project's venv)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
EIGEN=$($PY - <<'PY'
import glob, sysconfig
hits = glob.glob(sysconfig.get_paths()["purelib"] + "/cmeel.prefix/include/eigen3") or glob.glob("/usr/include/eigen3")
print(hits[0] if hits else "")
PY
)
[ -n "$EIGEN" ] || { echo "int16_bounds.sh: Eigen headers not found (pip install cmeel-eigen)" >&2; exit 1; }
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
pids=()
for v in kernel no_tanh one_chunk both; do
  mkdir -p "$TMP/$v"
  cp -r cpp/include "$TMP/$v/"
  $PY - "$TMP/$v/include/star/int16_kernels.hpp" "$v" <<'PY'
import sys
path, v = sys.argv[1:]
s = open(path).read()
edits = {
    "no_tanh": [("  if (L.tanh && nblk != nullptr) {", "  if (false) {")],
    "one_chunk": [("    chunk_end.push_back(np);\n  }", "    chunk_end.assign(1, np);\n  }")],
}
edits["both"] = edits["no_tanh"] + edits["one_chunk"]
for old, new in edits.get(v, []):
    assert s.count(old) == 1, f"{v}: the kernel changed, update this script ({old!r})"
    s = s.replace(old, new)
open(path, "w").write(s)
PY
  g++ -std=c++17 -O3 -DNDEBUG -I "$TMP/$v/include" -I "$EIGEN" \
    experiments/kernels/int16_vs_fp32.cpp -o "$TMP/$v/bench" -lpthread &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
for round in 1 2 3; do
  for v in kernel no_tanh one_chunk both; do
    echo "== round $round, $v"
    "$TMP/$v/bench"
  done
done
