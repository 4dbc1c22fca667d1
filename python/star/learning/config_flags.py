"""Command-line flags built from the config dataclasses (ReachConfig, PPOConfig, ...).

A field that a user may set from the command line carries `cli(help, ...)` as its
metadata; `add_config_flags` adds one flag per such field (default None: "keep the
config's value"), and `apply_config_flags` copies the flags the user gave onto a config.
The flag's name, type, choices and help live with the field, so a new option is one
field, not a field plus a parser line plus a copy line.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

_TYPES = {"int": int, "float": float, "str": str}


def cli(help: str, flag: str | None = None, choices: tuple[str, ...] | None = None) -> dict:
    """Field metadata: this field is the flag `flag` (default --field-name)."""
    return {"cli": {"help": help, "flag": flag, "choices": choices}}


def _flag_fields(cls: type) -> list[tuple[dataclasses.Field, dict[str, Any]]]:
    return [(f, f.metadata["cli"]) for f in dataclasses.fields(cls) if "cli" in f.metadata]


def _dest(cls: type, name: str) -> str:
    return f"_{cls.__name__}_{name}"


def add_config_flags(group: argparse._ActionsContainer, cls: type) -> None:
    """One flag per field of dataclass `cls` whose metadata has `cli(...)`."""
    for f, meta in _flag_fields(cls):
        flag = meta["flag"] or "--" + f.name.replace("_", "-")
        kw: dict[str, Any] = {"dest": _dest(cls, f.name), "default": None, "help": meta["help"]}
        if f.type == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        else:
            kw["type"] = _TYPES[str(f.type)]
            kw["metavar"] = f.name.upper()
            if meta["choices"]:
                kw["choices"] = list(meta["choices"])
        group.add_argument(flag, **kw)


def apply_config_flags(args: argparse.Namespace, cfg: Any) -> None:
    """Set on `cfg` every flag of its class that the command line gave."""
    for f, _ in _flag_fields(type(cfg)):
        value = getattr(args, _dest(type(cfg), f.name), None)
        if value is not None:
            setattr(cfg, f.name, value)


__all__ = ["add_config_flags", "apply_config_flags", "cli"]
