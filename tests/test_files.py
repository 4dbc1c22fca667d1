"""Atomic writes: readers see the old file or the new one, with normal permissions."""

import os
import stat

import pytest

from star import files


def test_atomic_write_replaces_whole_file_with_umask_permissions(tmp_path):
    p = tmp_path / "pool.json"
    files.atomic_write_json(p, {"a": 1})
    files.atomic_write_bytes(p, b"new")
    assert p.read_bytes() == b"new"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert [q.name for q in tmp_path.iterdir()] == ["pool.json"]
    assert files.sha256_file(p) == (
        "11507a0e2f5e69d5dfa40a62a1bd7b6ee57e6bcd85c67c9b8431b36fff21c437"
    )


def test_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    p = tmp_path / "partition_0000.npz"
    p.write_bytes(b"old")

    def boom(*_):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        files.atomic_write_bytes(p, b"new")
    assert p.read_bytes() == b"old"
    assert [q.name for q in tmp_path.iterdir()] == ["partition_0000.npz"]


def test_no_nan_is_ever_written_into_json(tmp_path):
    """Issue 13: a pool.json holding NaN is not JSON; strict readers refuse it."""
    import json

    p = tmp_path / "pool.json"
    files.atomic_write_json(
        p, {"P": float("nan"), "x": [1.0, float("inf"), {"y": -float("inf")}], "ok": 0.5}
    )
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"P": None, "x": [1.0, None, {"y": None}], "ok": 0.5}
