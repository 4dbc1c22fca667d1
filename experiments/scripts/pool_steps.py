"""What each step of a pool's training cost and gave, from its pool.json: a table row per
kind of actor (seeds, family-window sectors, inner actors, turned, turned and fine-tuned),
with the actors' count, their seconds of one core (train_seconds; the physics check not
included) and their physics success (each on its own tasks).

    python experiments/scripts/pool_steps.py --pool experiments/pools/drv90l-8KiB-one-command-v3

Used for docs/training.md, "One command from nothing".
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def kind(rec: dict[str, Any], seeds: set[int], key: int, inner: bool) -> str:
    """Which step made the actor of `rec` (partition `key`, or its inner actor)."""
    if inner:
        return "inner actor (FK, then PPO, in the side family's window)"
    if key in seeds:
        band = " (beyond the inner band)" if "r_xy_min_m" in rec else ""
        return f"seed{band}, {rec.get('trainer')}"
    if "joint1_window" in rec and rec.get("trainer") == "fk+ppo":
        return "family sector (FK, then PPO, in the side family's window)"
    band = ", split sector beyond the inner band" if "r_xy_min_m" in rec else ""
    return f"{rec.get('trainer')}{band}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pool", required=True)
    args = ap.parse_args()
    meta = json.loads((Path(args.pool) / "pool.json").read_text())
    seeds = set((meta.get("transfer") or {}).get("seeds") or [])
    rows: dict[str, list[dict[str, Any]]] = {}
    for k, rec in meta["partitions"].items():
        rows.setdefault(kind(rec, seeds, int(k), False), []).append(rec)
        if "inner" in rec:
            rows.setdefault(kind(rec["inner"], seeds, int(k), True), []).append(rec["inner"])
    print("| step | actors | seconds (sum) | seconds (each) | physics success |")
    print("|---|---|---|---|---|")
    total = 0.0
    for name, recs in sorted(rows.items(), key=lambda kv: -sum(r["train_seconds"] for r in kv[1])):
        secs = [float(r.get("train_seconds", 0.0)) for r in recs]
        su = [float(r["success_rate"]) for r in recs]
        total += sum(secs)
        print(f"| {name} | {len(recs)} | {sum(secs):,.0f} | {min(secs):.1f}-{max(secs):.1f} | "
              f"{min(su):.3f}-{max(su):.3f} |")  # fmt: skip
    walls = meta.get("train_wall_seconds_runs") or [meta.get("train_wall_seconds_this_run")]
    print(
        f"\ntraining seconds of one core, summed: {total:,.0f} (physics checks not "
        f"included); wall seconds of the runs: {walls}"
    )


if __name__ == "__main__":
    main()
