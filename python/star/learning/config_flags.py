"""Command-line settings of the config dataclasses: `--set SECTION.KEY=VALUE`, and the
former one-value flags that stay for recorded commands (`--lr 1e-4` is
`--set ppo.learning_rate=1e-4`).

A setting's key is where pool.json records it (train_config.ppo.learning_rate is
`ppo.learning_rate`), so a pool's record says how to ask for it again. Every setting
given, by --set or by a former flag, lands in one list in command-line order (the last
one of a key wins) and is typed here, at parse time; what a value must be is the
config's own check (PPOConfig.check).

ReachConfig's fields still carry `cli(help, flag)`: the former reach flags are read from
there (`former_flags`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence
from typing import Any

_TYPES = {"int": int, "float": float, "str": str, "bool": bool}
_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def cli(help: str, flag: str | None = None, choices: tuple[str, ...] | None = None) -> dict:
    """Field metadata: this field had the flag `flag` (default --field-name)."""
    return {"cli": {"help": help, "flag": flag, "choices": choices}}


def field_kinds(cls: type, section: str, skip: Sequence[str] = ()) -> dict[str, type]:
    """{"section.field": type} of a dataclass's bool, int, float and str fields."""
    return {
        f"{section}.{f.name}": _TYPES[str(f.type)]
        for f in dataclasses.fields(cls)
        if str(f.type) in _TYPES and f.name not in skip
    }


def former_flags(cls: type, section: str) -> dict[str, str]:
    """{flag: "section.field"} of the fields whose metadata has `cli(...)`."""
    out = {}
    for f in dataclasses.fields(cls):
        if "cli" in f.metadata:
            out[f.metadata["cli"]["flag"] or "--" + f.name.replace("_", "-")] = (
                f"{section}.{f.name}"
            )
    return out


def parse_value(key: str, raw: str, kind: type) -> Any:
    """raw as a `kind` value of setting `key`; ValueError saying what it must be."""
    if kind is bool:
        if raw.lower() in _TRUE + _FALSE:
            return raw.lower() in _TRUE
        raise ValueError(f"{key}={raw}: must be true or false")
    try:
        value = kind(raw)
    except ValueError:
        raise ValueError(
            f"{key}={raw}: must be {'an integer' if kind is int else 'a number'}"
        ) from None
    if kind is float and not math.isfinite(value):
        raise ValueError(f"{key}={raw}: must be a finite number")
    return value


class _Settings(argparse.Action):
    """--set KEY=VALUE: appends (key, typed value) to the settings list."""

    def __call__(
        self, parser: argparse.ArgumentParser, ns: argparse.Namespace, values: Any,
        option_string: str | None = None,
    ) -> None:  # fmt: skip
        key, sep, raw = str(values).partition("=")
        kinds: dict[str, type] = self.const
        if not sep or key not in kinds:
            known = ", ".join(kinds)
            raise argparse.ArgumentError(self, f"{values!r}: give KEY=VALUE, KEY one of {known}")
        _append(self, ns, key, raw, kinds[key])


class _FormerFlag(argparse.Action):
    """A former flag: appends (its key, typed value) to the settings list; a bool flag
    takes no value and has a --no- form."""

    def __call__(
        self, parser: argparse.ArgumentParser, ns: argparse.Namespace, values: Any,
        option_string: str | None = None,
    ) -> None:  # fmt: skip
        key, kind = self.const
        if kind is bool:
            values = "false" if str(option_string).startswith("--no-") else "true"
        _append(self, ns, key, str(values), kind)


def _append(
    action: argparse.Action, ns: argparse.Namespace, key: str, raw: str, kind: type
) -> None:
    try:
        value = parse_value(key, raw, kind)
    except ValueError as exc:
        raise argparse.ArgumentError(action, str(exc)) from None
    settings = list(getattr(ns, action.dest, None) or [])
    setattr(ns, action.dest, [*settings, (key, value)])


def add_settings(
    group: argparse._ActionsContainer,
    kinds: dict[str, type],
    former: dict[str, str],
    dest: str = "settings",
) -> None:
    """--set KEY=VALUE (keys: `kinds`), and the former flags (`former`: flag -> key),
    hidden from --help, all into args.<dest>."""
    group.add_argument(
        "--set", dest=dest, action=_Settings, const=kinds, metavar="KEY=VALUE", default=None,
        help="change one setting of the preset (repeatable; the last of a key wins). KEY "
        "is where pool.json records it: " + ", ".join(kinds),
    )  # fmt: skip
    for flag, key in former.items():
        kind = kinds[key]
        flags = [flag, "--no-" + flag[2:]] if kind is bool else [flag]
        group.add_argument(
            *flags, dest=dest, action=_FormerFlag, const=(key, kind),
            nargs=0 if kind is bool else None, help=argparse.SUPPRESS,
        )  # fmt: skip


def settings_of(args: argparse.Namespace, dest: str = "settings") -> dict[str, dict[str, Any]]:
    """The settings given, by section: {"ppo": {"learning_rate": 1e-4}, ...}; the last
    value of a key wins."""
    out: dict[str, dict[str, Any]] = {}
    for key, value in getattr(args, dest, None) or []:
        section, _, name = key.partition(".")
        out.setdefault(section, {})[name] = value
    return out


__all__ = ["add_settings", "cli", "field_kinds", "former_flags", "parse_value", "settings_of"]
