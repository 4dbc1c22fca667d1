"""Hardening III: today's features (streamed export, star example, --preset / --set,
--backend ray, star pools' evaluations, the records schema) tried as a hostile user.

Every test here failed on the code before the fix it names; each is fast (tiny pools,
tmp_path; the one training run is one partition for about a second) and needs no GPU.
"""

import argparse
import dataclasses
import json
import sys

import pytest

from star import files
from star.cli import build_parser, main
from star.kinematics.robots import load_robot


@pytest.fixture
def drv(tmp_path):
    """A tiny complete drv90l pool (P = 2, K = 4) at tmp_path/mine."""
    from conftest import new_pool

    return new_pool(tmp_path / "mine", load_robot("drv90l"), P=2, K=4, partitions=(0, 1))


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# ------------------------------------------------ 1. star export --blob


@pytest.mark.parametrize("how", ["same", "dot", "symlink"])
def test_blob_that_is_the_header_is_refused(drv, tmp_path, capsys, how):
    """Before: the header was written over the blob, and both "wrote" lines printed."""
    header = tmp_path / "out.h"
    blob = {"same": header, "dot": tmp_path / "." / "out.h", "symlink": tmp_path / "ln.bin"}[how]
    if how == "symlink":
        header.write_text("old header")
        blob.symlink_to(header)
    args = ["export", "--pool", str(drv.path), "--header", str(header), "--blob", str(blob)]
    assert main(args) == 2
    err = _one_line(capsys)
    assert "--blob" in err and "is the --header file" in err
    assert header.read_text() == "old header" if how == "symlink" else not header.exists()


def test_export_robot_with_network_files_is_refused(drv, tmp_path, capsys):
    """Before: --robot was silently ignored with --network."""
    args = ["export", "--network", str(drv.path / "partition_0000.npz"), "--robot", "panda"]
    assert main([*args, "--header", str(tmp_path / "n.h"), "--blob", str(tmp_path / "n.bin")]) == 2
    assert "--robot needs --pool" in _one_line(capsys)
    assert not list(tmp_path.glob("n.*"))


def test_export_into_a_read_only_folder_is_refused_before_the_work(drv, tmp_path, capsys,
                                                                   monkeypatch):  # fmt: skip
    """Before: the networks were quantised (and a blob could be written) first."""
    import errno

    from star.cli import export

    def refuse(*a, dir=None, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(dir))

    def no_work(*a, **k):
        raise AssertionError("the export ran: the output folder was not checked first")

    monkeypatch.setattr(files.tempfile, "mkstemp", refuse)
    monkeypatch.setattr(export, "_pool_networks", no_work)
    args = ["export", "--pool", str(drv.path), "--header", str(tmp_path / "ro" / "x.h")]
    assert main([*args, "--blob", str(tmp_path / "x.bin")]) == 2
    assert "read-only" in _one_line(capsys)


# ------------------------------------------------ 2. star example c


def test_example_keeps_an_edited_copy(tmp_path, capsys):
    """Before: an edited pool_example.c in -o was replaced without a word."""
    assert main(["example", "c", "-o", str(tmp_path)]) == 0
    mine = tmp_path / "pool_example.c"
    mine.write_text(mine.read_text() + "/* my change */\n")
    capsys.readouterr()
    assert main(["example", "c", "-o", str(tmp_path)]) == 2
    assert "differs from STAR's pool_example.c" in _one_line(capsys)
    assert mine.read_text().endswith("/* my change */\n")
    mine.unlink()  # STAR's own copy is replaced as before
    assert main(["example", "c", "-o", str(tmp_path)]) == 0
    assert main(["example", "c", "-o", str(tmp_path)]) == 0


# ------------------------------------------------ 3. star train --preset / --set

_TRAIN = ["train", "--robot", "panda", "--budget", "4KiB", "--partitions", "2",
          "--max-seconds", "1", "--eval-targets", "50", "--bank-size", "2000"]  # fmt: skip


@pytest.mark.parametrize(
    "setting, message",
    [
        ("ppo.learning_rate=-1", "learning_rate -1.0: must be > 0"),
        ("ppo.gamma=2", "gamma 2.0: must be in [0, 1]"),
        ("ppo.gae_lambda=-0.5", "gae_lambda -0.5: must be in [0, 1]"),
        ("ppo.clip_coef=0", "clip_coef 0.0: must be > 0"),
        ("ppo.max_grad_norm=-1", "max_grad_norm -1.0: must be > 0"),
        ("ppo.desired_kl=0", "desired_kl 0.0: must be > 0"),
        ("ppo.lr_min=1", "need 0 < lr_min <= lr_max"),
        ("ppo.num_minibatches=99999", "num_minibatches 99999: at most batch_size 3840"),
        ("reach.episode_steps=0", "episode_steps must be an integer >= 1, got 0"),
    ],
)
def test_set_values_that_cannot_train_are_refused(tmp_path, capsys, setting, message):
    """Before: the first six trained (a silently useless pool), num_minibatches crashed
    mid-run, and episode_steps 0 was blamed on group_size."""
    out = tmp_path / "pool"
    assert main([*_TRAIN, "--out", str(out), "--set", setting]) == 2
    assert message in _one_line(capsys)
    assert not out.exists()


def test_table_one_and_the_presets_pass_the_checks():
    from star.learning.ppo.config import PPOConfig
    from star.learning.presets import PRESETS

    for preset in PRESETS.values():
        preset.ppo().check(episode_steps=preset.reach(0.005).episode_steps)
    with pytest.raises(ValueError, match="ent_coef -0.1: must be >= 0"):
        dataclasses.replace(PPOConfig(), ent_coef=-0.1).check()


@pytest.mark.parametrize(
    "extra, differs",
    [
        (["--preset", "paper"], "reach.episode_steps 1 (this command: 15)"),
        (["--set", "ppo.learning_rate=1e-4"], "ppo.learning_rate 0.0003 (this command: 0.0001)"),
        (["--lr", "1e-4"], "ppo.learning_rate 0.0003"),
        (["--no-arm-families"], "arm_families True (this command: False)"),
    ],
)
def test_a_pool_continued_with_another_recipe_is_refused(tmp_path, capsys, extra, differs):
    """Before: the rest of a star-preset pool trained with the paper's (or another --set)
    recipe while pool.json's train_config still named the first: a mixed pool."""
    out = tmp_path / "pool"
    assert main([*_TRAIN, "--out", str(out), "--only", "0"]) == 0
    before = (out / "pool.json").read_bytes()
    capsys.readouterr()
    assert main([*_TRAIN, "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("star: error:") == 1, err
    assert "trained with other settings" in err and differs in err
    assert (out / "pool.json").read_bytes() == before
    assert sorted(p.name for p in out.glob("partition_*.npz")) == ["partition_0000.npz"]
    # training longer is no other recipe: the same command with more time continues it
    assert main([*_TRAIN, "--out", str(out), "--max-seconds", "2", "--only", "0"]) == 0


# ------------------------------------------------ 4. --backend ray


@pytest.mark.parametrize("address", ["garbage", "host:0", "host:70000", "", "ray://:1"])
def test_a_ray_address_that_is_none_is_refused_before_the_pool(tmp_path, capsys, address):
    """Before: Ray's own "Invalid address format: garbage", after --out was made."""
    pytest.importorskip("ray")
    out = tmp_path / "pool"
    assert main([*_TRAIN, "--out", str(out), "--backend", "ray", "--address", address]) == 2
    assert "--address" in _one_line(capsys)
    assert not out.exists()


def test_ray_missing_is_refused_before_the_pool(tmp_path, capsys, monkeypatch):
    """Before: the refusal came after --out and its pool.json were made."""
    monkeypatch.setitem(sys.modules, "ray", None)
    out = tmp_path / "pool"
    assert main([*_TRAIN, "--out", str(out), "--backend", "ray"]) == 2
    assert 'pip install ".[ray]"' in _one_line(capsys)
    assert not out.exists()


def test_the_ray_address_forms():
    from star.cli.train import _RAY_ADDRESS

    for ok in ("10.0.0.5:6379", "head.example:6379", "ray://head:10001", "auto", "[::1]:6379"):
        assert _RAY_ADDRESS.fullmatch(ok), ok


# ------------------------------------------------ 5, 7. records: pool.json by hand


def _edit(pool, change) -> None:
    path = pool.path / "pool.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _evaluation(targets):
    return {"partition": None, "precision": "fp32", "targets": targets, "success": 0.5}


@pytest.mark.parametrize("targets", [-5, 0, 10**400])
def test_pools_refuses_an_evaluation_of_no_tasks_or_absurdly_many(drv, capsys, targets):
    """Before: star pools showed "0.5000 (-5)", or a 400-digit task count."""
    _edit(drv, lambda d: d.__setitem__("evaluations", [_evaluation(targets)]))
    assert main(["pools", "--dir", str(drv.path.parent)]) == 0
    err = capsys.readouterr().err
    assert "skipped" in err and "evaluation 0's targets must be an integer in [1, 2**63 - 1]" in err
    assert len(err) < 400  # the number itself is not printed


def test_pools_takes_an_evaluation_without_a_task_count(drv, capsys):
    _edit(drv, lambda d: d.__setitem__("evaluations", [_evaluation(None)]))
    assert main(["pools", "--dir", str(drv.path.parent), "--json"]) == 0
    captured = capsys.readouterr()
    assert "skipped" not in captured.err and "mine" in captured.out


@pytest.mark.parametrize("value", [0, -1, 10**400])
def test_a_budget_of_no_bytes_is_refused(drv, capsys, value):
    """Before: star pools showed a budget of -1 bytes or a 400-digit one."""
    _edit(drv, lambda d: d.__setitem__("budget_bytes", value))
    assert main(["eval", "--pool", str(drv.path), "--targets", "1"]) == 2
    err = _one_line(capsys)
    assert "pool.json: budget_bytes must be an integer in [1, 9223372036854775807]" in err
    assert len(err) < 300


def test_a_huge_or_nested_value_is_shown_short(drv, capsys):
    """Before: the whole value was printed (a 400-digit integer, a whole nest)."""
    _edit(drv, lambda d: d.__setitem__("K", 10**400))
    assert main(["eval", "--pool", str(drv.path), "--targets", "1"]) == 2
    assert "K must be an integer in [1, 1048576], got an integer of 1329 bits" in _one_line(capsys)
    _edit(drv, lambda d: d.__setitem__("K", {"a": [[[list(range(100))]]]}))
    assert main(["eval", "--pool", str(drv.path), "--targets", "1"]) == 2
    err = _one_line(capsys)
    assert "K must be" in err and err.rstrip().endswith("...") and len(err) < 300


def test_an_integer_python_will_not_read_is_a_corrupted_pool(drv, capsys):
    """Before: "Exceeds the limit (4300 digits) for integer string conversion", naming no
    file."""
    path = drv.path / "pool.json"
    path.write_text(path.read_text().replace('"K": 4', '"K": 1' + "0" * 5000))
    assert main(["eval", "--pool", str(drv.path), "--targets", "1"]) == 2
    err = _one_line(capsys)
    assert str(path) in err and "corrupted" in err


@pytest.mark.parametrize("meta", ["[" * 100_000 + "]" * 100_000, '{"x": 1' + "0" * 5000 + "}"])
def test_a_network_files_meta_nested_or_huge_is_one_line(drv, tmp_path, capsys, meta):
    """Before: a RecursionError or the 4,300-digit ValueError escaped as a traceback."""
    import numpy as np

    arrays = dict(np.load(drv.path / "partition_0000.npz"))
    arrays["meta"] = np.array(meta)
    np.savez(tmp_path / "net.npz", **arrays)
    assert main(["export", "--network", str(tmp_path / "net.npz"), "--header",
                 str(tmp_path / "n.h")]) == 2  # fmt: skip
    assert "'meta' is not valid JSON" in _one_line(capsys)


def test_a_failed_save_keeps_the_old_pool_json(drv, monkeypatch):
    path = drv.path / "pool.json"
    before = path.read_bytes()

    def fail(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "replace", fail)
    drv.meta["later_commands"] = ["star train ..."]
    with pytest.raises(OSError, match="No space"):
        drv.save_meta()
    assert path.read_bytes() == before
    assert not [p for p in drv.path.iterdir() if p.name.endswith(".tmp")]


# ------------------------------------------------ --help


def _subparsers():
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_help_shows_no_empty_default_and_shows_a_zero_one():
    """Before: "--dir DIR ... (default: [])", "--bounds ... (default: [])", and --seed's
    default 0 hidden (0 == False)."""
    helps = {name: p.format_help() for name, p in _subparsers().items()}
    for name, text in helps.items():
        assert "(default: [])" not in text and "(default: None)" not in text, name
    assert "training seed (default: 0)" in helps["train"]


@pytest.mark.parametrize("command", ["export", "example", "train", "pools", "eval", "render"])
def test_every_option_has_help(command):
    """Before: render's --fps, --width and --height had none."""
    for action in _subparsers()[command]._actions:
        assert action.help, (command, action.option_strings or action.dest)
