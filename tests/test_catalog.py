"""Pools by name (star.catalog, `star pools`, `--pool NAME`) and the CLI's basics."""

import json
import subprocess
import sys

import pytest

from star.catalog import POOL_PATH_ENV, list_pools, record_evaluation, resolve_pool
from star.cli import main
from star.hardware.network_file import TANH_ID
from star.kinematics.robots import load_robot

SHIPPED = ("panda-32KiB-fp32-ppo-P128", "drv90l-8KiB-fp32-ppo-P512")


def _user_pool(root, name="mine"):
    from conftest import new_pool

    return new_pool(root / name, load_robot("drv90l"), P=4, K=4, partitions=(1,))


def test_shipped_pools_are_found_by_name_and_listed_with_their_measured_success():
    entries = {e.name: e for e in list_pools()}
    for name in SHIPPED:
        e = entries[name]
        assert e.shipped and e.complete and e.trainer == "ppo + transfer"
        assert resolve_pool(name) == e.path
        # the whole-space checks recorded in pool.json (star eval --record)
        assert e.whole_space["targets_fp32"] >= 5000 and e.whole_space["success"] >= 0.98
        assert e.whole_space["success_int16"] >= 0.98
    # experiment pools are not shipped
    assert not [n for n in entries if "-v5" in n or n.endswith("-fk-P8")]


def test_user_pools_by_dir_and_environment(tmp_path, monkeypatch, capsys):
    _user_pool(tmp_path)
    with pytest.raises(FileNotFoundError, match="no weight pool named 'mine'.*star pools"):
        resolve_pool("mine")
    assert resolve_pool("mine", [tmp_path]) == tmp_path / "mine"
    assert resolve_pool(tmp_path / "mine") == tmp_path / "mine"
    monkeypatch.setenv(POOL_PATH_ENV, str(tmp_path))
    e = {x.name: x for x in list_pools()}["mine"]
    assert (e.shipped, e.trained, e.P, e.partition_success) == (False, 1, 4, 0.0)
    assert main(["pools", "--robot", "drv90l"]) == 0
    out = capsys.readouterr().out
    assert "mine (user)" in out and "1/4" in out and "panda-" not in out
    assert max(len(line) for line in out.splitlines()) <= 120
    assert main(["pools", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} >= {"mine (user)", *SHIPPED}


def test_a_folder_without_pool_json_is_a_clear_error(tmp_path, capsys):
    assert main(["eval", "--pool", str(tmp_path), "--targets", "1"]) == 2
    assert "is not a weight pool: pool.json not found" in capsys.readouterr().err
    assert main(["eval", "--pool", str(tmp_path / "absent"), "--targets", "1"]) == 2
    assert "no weight pool at" in capsys.readouterr().err


def test_eval_record_appends_to_pool_json(tmp_path, monkeypatch):
    pool = _user_pool(tmp_path)
    monkeypatch.setenv(POOL_PATH_ENV, str(tmp_path))
    before = json.loads((pool.path / "pool.json").read_text())
    args = ["eval", "--pool", "mine", "--partition", "1", "--targets", "3", "--record"]
    assert main(args) == 0
    after = json.loads((pool.path / "pool.json").read_text())
    (ev,) = after["evaluations"]
    assert ev["targets"] == 3 and ev["partition"] == 1 and 0 <= ev["success"] <= 1
    assert ev["command"] == "star " + " ".join(args)
    assert {k: v for k, v in after.items() if k != "evaluations"} == before
    record_evaluation(pool.path, {"partition": None, "precision": "fp32", "success": 0.25}, "")
    e = {x.name: x for x in list_pools()}["mine"]
    assert e.whole_space["success"] == 0.25  # only whole-space records count there
    # int16 records carry the tanh unit they were measured with; another unit's do not count
    record_evaluation(pool.path, {"partition": None, "precision": "int16", "success": 0.5}, "")
    meta = json.loads((pool.path / "pool.json").read_text())
    assert meta["evaluations"][-1]["tanh"] == TANH_ID
    meta["evaluations"].append({**meta["evaluations"][-1], "tanh": "table513", "success": 0.1})
    (pool.path / "pool.json").write_text(json.dumps(meta))
    e = {x.name: x for x in list_pools()}["mine"]
    assert e.whole_space["success_int16"] == 0.5


def test_bare_star_prints_help_and_version(capsys):
    assert main([]) == 0
    assert "pools" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    from star import __version__

    assert capsys.readouterr().out.strip() == f"star {__version__}"
    from importlib.metadata import version

    assert version("star-robotics") == __version__  # pyproject.toml's
    run = subprocess.run(
        [sys.executable, "-m", "star", "--version"], capture_output=True, text=True, check=True
    )
    assert run.stdout.strip() == f"star {__version__}"


@pytest.mark.parametrize(
    "cmd, shown", [("eval", "(default: 2000)"), ("train", "(default: 0.98)"), ("pools", "")]
)
def test_help_shows_defaults(cmd, shown, capsys):
    with pytest.raises(SystemExit):
        main([cmd, "--help"])
    out = capsys.readouterr().out
    assert shown in out and "(default: None)" not in out and "(default: False)" not in out


def test_pools_shows_the_evaluation_with_the_most_tasks_and_its_count(tmp_path, capsys):
    pool = _user_pool(tmp_path)
    for n, rate in ((5000, 0.98), (10000, 0.99), (20, 1.0), (10000, 0.985)):
        result = {"partition": None, "precision": "fp32", "success": rate, "targets": n}
        record_evaluation(pool.path, result, "")
    e = {x.name: x for x in list_pools([tmp_path])}["mine"]
    # the later 20-task check does not replace a 10,000-task one; of equals, the latest
    assert e.whole_space["success"] == 0.985 and e.whole_space["targets_fp32"] == 10000
    assert main(["pools", "--dir", str(tmp_path)]) == 0
    assert "0.9850 / - (10k)" in capsys.readouterr().out


def test_a_wrong_case_or_misspelt_pool_name_gets_a_did_you_mean():
    with pytest.raises(FileNotFoundError, match="did you mean 'panda-32KiB-fp32-ppo-P128'"):
        resolve_pool("PANDA-32KiB-fp32-ppo-P128")
    with pytest.raises(FileNotFoundError, match="did you mean 'drv90l-8KiB-fp32-ppo-P512'"):
        resolve_pool("drv90l-8KiB-fp32-ppo-P51")
    with pytest.raises(FileNotFoundError) as exc:
        resolve_pool("zzz")
    assert "did you mean" not in str(exc.value)
