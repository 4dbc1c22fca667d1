"""Where the project's data lives: MJCF models, hardware specs, weight pools."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def models_dir() -> Path:
    """The `models/` folder: installed as star/models, or the source tree's."""
    for candidate in (_HERE / "models", _HERE.parents[1] / "models"):
        if (candidate / "panda.xml").is_file():
            return candidate
    raise FileNotFoundError(
        f"STAR's models/ folder was not found next to {_HERE} nor in the source tree; "
        "reinstall the package (pip install .)"
    )


def cpp_file(folder: str, name: str) -> Path:
    """A C file STAR ships (cpp/embedded/, cpp/examples/): installed as star/<folder>/
    (CMakeLists.txt), or the source tree's cpp/<folder>/ (an editable install)."""
    for candidate in (_HERE / folder / name, _HERE.parents[1] / "cpp" / folder / name):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"STAR's {name} was not found in {_HERE / folder} nor in the source tree's "
        f"cpp/{folder}/; reinstall the package (pip install .)"
    )
