"""The `star` command line: info, plot-task-space and its error messages."""

import json
import subprocess
import sys

import pytest

from star.cli import main


def test_info_json(capsys):
    assert main(["info", "--robot", "panda", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["robot"] == "panda" and info["dof"] == 7
    assert len(info["joints"]) == 7
    assert info["joints"][3]["hi_rad"] == pytest.approx(-0.0698)
    assert info["task_space"]["r_max"] > 0.8


def test_info_text(capsys):
    assert main(["info", "--robot", "drv90l"]) == 0
    out = capsys.readouterr().out
    assert "6 DoF" in out and "task space" in out


def test_unknown_robot_lists_known_ones(capsys):
    assert main(["info", "--robot", "ur5"]) == 2
    err = capsys.readouterr().err
    assert "panda" in err and "drv90l" in err


def test_plot_task_space(tmp_path):
    out = tmp_path / "fig5.png"
    assert (
        main(
            [
                "plot-task-space",
                "--robot",
                "panda",
                "--partitions",
                "32",
                "--samples",
                "2000",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "fig5.png.tmp").exists()


def test_plot_bad_partitions(tmp_path, capsys):
    assert (
        main(
            [
                "plot-task-space",
                "--robot",
                "panda",
                "--partitions",
                "0",
                "-o",
                str(tmp_path / "x.png"),
            ]
        )
        == 2
    )
    assert "P must be" in capsys.readouterr().err


def test_console_script_runs():
    res = subprocess.run(
        [sys.executable, "-m", "star.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "plot-task-space" in res.stdout


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--episode-steps", "3"], "needs one-shot tasks"),
        (["--batch-size", "150", "--num-steps", "15"], "must divide the 10 environments"),
        (["--std-joint-ratio", "0.5"], "(--std-joint-ratio) 0.5: must be 0"),
        (["--hard-task-share", "1.5"], "(--hard-task-share) 1.5: must be in [0, 1]"),
        (["--bound-coef", "-1"], "(--bound-coef) -1.0: must be >= 0"),
        (["--hard-task-power", "0"], "(--hard-task-power) 0.0: must be > 0"),
        (["--hard-task-share", "0.5", "--actor-inputs", "all"], "(--actor-inputs target)"),
    ],
)
def test_train_refuses_bad_ppo_options_before_making_a_pool(tmp_path, capsys, extra, message):
    out = tmp_path / "pool"
    args = ["train", "--robot", "panda", "--budget", "1KiB", "--partitions", "4"]
    assert main([*args, "--group-size", "8", *extra, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # nothing written, so a corrected command can use the folder


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--partitions", "0"], "--partitions 0: must be >= 1"),
        (["--partitions", "-1"], "--partitions -1: must be >= 1"),
        (["--partitions", str(2**40)], "must be >= 1 and <= 65536"),
        (["--partitions", "4", "--fk-steps", "0"], "--fk-steps 0: must be >= 1"),
        (["--partitions", "4", "--max-seconds", "nan"], "--max-seconds nan"),
        (["--partitions", "4", "--max-seconds", "-5"], "--max-seconds -5.0: must be > 0"),
        (["--partitions", "4", "--tau", "0"], "--tau 0.0: must be > 0"),
        (["--partitions", "4", "--rho", "1.5"], "--rho 1.5: must be > 0 and <= 1"),
        (["--partitions", "4", "--workers", "0"], "--workers 0"),
        (["--partitions", "4", "--threads", "0"], "--threads 0"),
        (["--partitions", "4", "--hidden", "0"], "--hidden 0"),
        (["--partitions", "4", "--eval-targets", "0"], "--eval-targets 0"),
        (["--partitions", "4", "--bank-size", "0"], "--bank-size 0"),
        (["--partitions", "4", "--fine-tune-seconds", "inf"], "--fine-tune-seconds inf"),
        (["--partitions", "4", "--seeds", "4"], "--seeds 4: must be a partition in [0, 4)"),
        (["--partitions", "2", "--budget", "99999999999999999999GiB"], "give a smaller budget"),
    ],
)
def test_train_refuses_nonsense_settings_before_writing(tmp_path, capsys, extra, message):
    out = tmp_path / "pool"
    args = ["train", "--robot", "panda", "--budget", "1KiB", *extra, "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_eval_refuses_zero_targets(capsys):
    assert main(["eval", "--pool", "nowhere", "--targets", "0"]) == 2
    assert "--targets 0: must be >= 1" in capsys.readouterr().err
