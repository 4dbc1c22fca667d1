"""A run's log.csv: one row per iteration (LOG_FIELDS), rewritten from the checkpoint's
history when a stopped run continues (rows logged after the checkpoint are redone)."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

LOG_FIELDS = [
    "iteration",
    "seconds",
    "samples",
    "success",
    "mean_distance",
    "median_distance",
    "rollout_success",
    "rollout_median_distance",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "value_loss",
    "policy_loss",
    "learning_rate",
    "mean_std",
    "alpha",
    "ema_success",
    "ema_median_distance",
]


def start_log(path: Path | None, history: Sequence[dict[str, float]] = ()) -> None:
    """log.csv anew: the header, then `history`'s rows (a continued run's)."""
    if path is None:
        return
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(LOG_FIELDS)
        w.writerows([row.get(k, "") for k in LOG_FIELDS] for row in history)


def append_row(path: Path | None, row: dict[str, float]) -> None:
    if path is not None:
        with open(path, "a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in LOG_FIELDS])


def progress_text(row: dict[str, float]) -> str:
    """The progress line's text for one iteration's row (seconds, success, mm, std)."""
    text = (
        f"{row['seconds']:.0f}s success {row['success']:.3f} "
        f"median {1000 * row['median_distance']:.1f}mm kl {row['approx_kl']:.4f} "
        f"std {row['mean_std']:.4f}"
    )
    if math.isnan(row["ema_success"]):  # no weight average
        return text
    return text + f" ema success {row['ema_success']:.3f}"


__all__ = ["LOG_FIELDS", "append_row", "progress_text", "start_log"]
