"""Fig. 3, STAR's answer: the actor size and P Algorithm 1 accepts for each DoF set-up.

Reads the `search.json` records of Algorithm 1 runs (`star train --search`) and writes,
per set-up, the budget, K, the actor's bytes and the fewest partitions accepted. The
Panda and the DRV90L use the shipped PPO searches behind their complete pools; the
5-DoF and 4-DoF DRV90L variants the FK searches made by the commands in SEARCHES.

The dual arm (8 DoF): STAR runs one controller per arm, each with its own base-centred
sphere, selector and pool (the arms do not move each other's flange), so a task loads
two actors, each of the 4-DoF arm's size. Its row is the 4-DoF search's, counted so.

    python experiments/fig3/star_answer.py --out models/fig3/star.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from star.hardware.sizing import actor_bytes

#: set-up -> (dof of one actor, search folder, command that made it)
SEARCHES = {
    "drv90l-5dof": (
        5,
        "experiments/fig3/star/drv90l-5dof-8KiB-fk-search",
        "star train --robot drv90l-5dof --no-floor --budget 8KiB --precision fp32 --search "
        "--rho 0.98 --trainer fk --only 0 --fk-steps 20000 --max-seconds 150 "
        "--eval-targets 1000 --threads 1 --seed 0 --search-start 64 --max-partitions 1024 "
        "--out experiments/fig3/star/drv90l-5dof-8KiB-fk-search",
    ),
    "drv90l": (6, "models/pools/drv90l-8KiB-fp32-ppo-search", "see its MODEL.md"),
    "panda": (7, "models/pools/panda-32KiB-fp32-ppo-search", "see its MODEL.md"),
    "drv90l-dual-8dof": (
        4,
        "experiments/fig3/star/drv90l-4dof-8KiB-fk-search",
        "star train --robot drv90l-4dof --no-floor --budget 8KiB --precision fp32 --search "
        "--rho 0.98 --trainer fk --only 0 --fk-steps 20000 --max-seconds 150 "
        "--eval-targets 1000 --threads 1 --seed 0 --search-start 64 --max-partitions 1024 "
        "--out experiments/fig3/star/drv90l-4dof-8KiB-fk-search",
    ),
}


def answer(setup: str, dof: int, folder: str, cmd: str) -> dict | None:
    path = Path(folder) / "search.json"
    if not path.is_file():
        print(f"{setup}: no search record at {path} (run: {cmd})")
        return None
    recs = json.loads(path.read_text())["records"]
    ok = [r for r in recs if r["accepted"]]
    best = min(ok, key=lambda r: r["P"]) if ok else max(recs, key=lambda r: r["success"])
    arms = 2 if setup.endswith("dual-8dof") else 1
    return {
        "setup": setup,
        "dof": dof * arms,
        "arms": arms,
        "budget_bytes": best["budget_bytes"],
        "K": best["K"],
        "actor_bytes": actor_bytes(dof, best["K"], best["precision"]),
        "P": best["P"] if ok else None,
        "success": best["success"],
        "trainer": best["trainer"],
        "tried": sorted((r["P"], r["success"]) for r in recs),
        "source": f"{folder} ({best['trainer']})",
        "command": cmd,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    points = [a for s, v in SEARCHES.items() if (a := answer(s, *v)) is not None]
    out = Path(args.out)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(
        json.dumps(
            {
                "command": f"python experiments/fig3/star_answer.py --out {args.out}",
                "points": points,
            },
            indent=1,
        )
        + "\n"
    )
    os.replace(tmp, out)
    for p in points:
        print(f"{p['setup']:18s} K {p['K']:3d} {p['actor_bytes']:6d} B  P {p['P']}")


if __name__ == "__main__":
    main()
