"""Baseline networks on disk: models/baselines/<name>.npz (star.hardware.network_file, no pickle)
and finding them by robot and kind (see star.paper.baselines)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from star.layers import Layers
from star.paper.baselines.controllers import heuristic_width

if TYPE_CHECKING:
    from star.kinematics.robots import Robot


def baselines_dir() -> Path:
    from star.paths import models_dir

    return models_dir() / "baselines"


def save_network(path: Path, layers: Layers, meta: dict[str, Any]) -> None:
    """Store a baseline network as one star.hardware.network_file .npz (meta inside), atomically."""
    from star.hardware.network_file import save_network as save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(path.with_suffix(".npz"), list(layers), meta)


def load_network(path: str | Path) -> tuple[Layers, dict[str, Any]]:
    """(layers, meta) of a stored baseline network; path with or without .npz.

    A missing, truncated or corrupted file raises star.hardware.network_file.NetworkFileError.
    """
    from star.hardware.network_file import load_network as load_file

    p = Path(path)
    net = load_file(p if p.suffix == ".npz" else p.with_suffix(".npz"))
    if net.precision != "fp32":
        raise ValueError(f"baseline network {p} must be fp32, found {net.precision}")
    return [(W, b) for W, b in net.layers], dict(net.meta)


def find_baseline(robot: str, kind: str, folder: str | Path | None = None) -> Path | None:
    p = Path(folder) if folder is not None else baselines_dir()
    cand = p / f"{robot}-{kind}"
    return cand if cand.with_suffix(".npz").is_file() else None


def find_heuristic_networks(robot: str, folder: str | Path | None = None) -> dict[int, Path]:
    """Stored heuristic networks (``<robot>-heuristic-P<P>.npz``) by the P they were
    trained at."""
    import re

    p = Path(folder) if folder is not None else baselines_dir()
    out = {}
    for f in sorted(p.glob(f"{robot}-heuristic-P*.npz")):
        m = re.fullmatch(rf"{re.escape(robot)}-heuristic-P(\d+)\.npz", f.name)
        if m:
            out[int(m.group(1))] = f
    return out


def pick_heuristic_network(
    robot: Robot, nets: dict[int, tuple[Layers, dict[str, Any]]], P: int
) -> int | None:
    """Which stored network (by its trained P) serves the heuristic at P: one of the
    heuristic's width at P whose P divides P, the largest such (the narrowest start
    region that still covers a partition); None when there is none."""
    K = heuristic_width(robot, P)
    fits = [Pt for Pt, (_, m) in nets.items() if P % Pt == 0 and int(m["K"]) == K]
    return max(fits) if fits else None
