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
        (["--set", "ppo.std_joint_ratio=0.5"], "(--std-joint-ratio) 0.5: must be 0"),
        (["--set", "ppo.std_feedback=0"], "needs the steered std"),
        (["--set", "ppo.ema_decay=1.5"], "ema_decay (--ema-decay) 1.5: must be in (0, 1)"),
        (["--set", "reach.episode_steps=3"], "needs one-shot tasks"),
        (["--preset", "paper", "--set", "ppo.group_size=8"], "needs one-shot tasks"),
    ],
)
def test_train_refuses_bad_ppo_options_before_making_a_pool(tmp_path, capsys, extra, message):
    out = tmp_path / "pool"
    args = ["train", "--robot", "panda", "--budget", "1KiB", "--partitions", "4"]
    assert main([*args, "--group-size", "8", *extra, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # nothing written, so a corrected command can use the folder


def _train_args(*extra):
    from star.cli import build_parser

    argv = ["train", "--robot", "panda", "--budget", "1KiB", "--partitions", "4"]
    return build_parser().parse_args([*argv, *extra, "--out", "unused"])


def _recipe(*extra):
    from star.cli.train import _preset_defaults, build_spec

    args = _train_args(*extra)
    _preset_defaults(args)
    spec, _ = build_spec(args, 7)
    return args, spec


def test_train_presets_and_settings():
    """--preset picks the reach task, PPO and transfer; --set and a former flag are the
    same setting, the last of a key wins."""
    from star.learning.envs import ReachConfig
    from star.learning.ppo import PPOConfig, TaskGroups
    from star.learning.presets import default_ppo_config, default_reach_config

    args, spec = _recipe()
    assert (args.transfer, args.arm_families) == (True, True)
    assert spec.reach == default_reach_config() and spec.ppo.groups == TaskGroups(8)
    want = default_ppo_config().to_dict()
    want.update(max_iterations=100_000, max_seconds=600.0, stop_success=0.99)
    assert spec.ppo.to_dict() == want
    args, paper = _recipe("--preset", "paper")
    assert (args.transfer, args.arm_families) == (False, False)
    assert paper.reach == ReachConfig() and paper.ppo.options() == []
    assert paper.ppo.to_dict() == dict(PPOConfig().to_dict(), **{
        k: want[k] for k in ("max_iterations", "max_seconds", "stop_success")})  # fmt: skip
    _, former = _recipe(
        "--lr", "1e-4", "--no-keep-best", "--group-size", "1", "--episode-steps", "3"
    )
    _, new = _recipe(
        "--set", "ppo.learning_rate=1e-4", "--set", "ppo.keep_best=false",
        "--set", "ppo.group_size=1", "--set", "reach.episode_steps=3",
    )  # fmt: skip
    assert former == new and new.ppo.groups is None and not new.ppo.keep_best
    assert (new.ppo.learning_rate, new.reach.episode_steps) == (1e-4, 3)
    _, last = _recipe("--set", "ppo.learning_rate=1e-4", "--lr", "2e-4")
    assert last.ppo.learning_rate == 2e-4
    args, _ = _recipe("--preset", "paper", "--transfer")
    assert args.transfer and not args.arm_families
    assert args.seed_trainer is None  # the paper's seeds: PPO, as its partitions


def test_train_fk_flags_are_the_fk_configs():
    """--fk-steps and --fk-batch default to FKConfig's (the CLI does not import it)."""
    from star.learning.fk_trainer import FKConfig

    args, spec = _recipe()
    assert (args.fk_batch, spec.fk.batch_size) == (FKConfig.batch_size, FKConfig.batch_size)
    assert _recipe("--fk-batch", "4096")[1].fk.batch_size == 4096


def test_train_transfer_defaults_are_the_transfer_specs():
    """The flags' defaults are TransferSpec's (the CLI does not import it, for speed);
    the star preset's PPO seeds train by FK first, other trainers' seeds by theirs."""
    from star.learning.spec import TransferSpec

    args, _ = _recipe()
    assert args.fine_tune_seconds == TransferSpec.fine_tune_seconds
    assert args.family_fk_steps == TransferSpec.family_fk_steps
    assert args.seed_trainer == "fk+ppo"
    assert _recipe("--trainer", "fk")[0].seed_trainer is None
    assert _recipe("--seed-trainer", "ppo")[0].seed_trainer == "ppo"
    # PPO stops at rho + 0.01, but short of 1.0, which 2,048 held-out tasks cannot tell
    assert _recipe("--rho", "0.99")[1].ppo.stop_success == 0.999
    assert _recipe("--rho", "0.99", "--stop-success", "1")[1].ppo.stop_success == 1.0


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--set", "ppo.nonsense=1"], "KEY one of ppo.learning_rate"),
        (["--set", "ppo.max_seconds=5"], "KEY one of"),  # star train's own --max-seconds
        (["--set", "ppo.learning_rate"], "give KEY=VALUE"),
        (["--set", "ppo.batch_size=1.5"], "ppo.batch_size=1.5: must be an integer"),
        (["--set", "ppo.keep_best=maybe"], "must be true or false"),
        (["--lr", "nan"], "ppo.learning_rate=nan: must be a finite number"),
    ],
)
def test_train_refuses_a_setting_it_cannot_read(capsys, extra, message):
    with pytest.raises(SystemExit):
        _train_args(*extra)
    assert message in capsys.readouterr().err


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


def test_train_ends_with_the_pool_against_rho_and_what_to_try_next(tmp_path, capsys):
    from conftest import new_pool, random_actor
    from star.cli.train import standing
    from star.kinematics.robots import load_robot

    pool = new_pool(tmp_path / "p", load_robot("drv90l"), P=4, K=4)
    for i, rate in ((0, 0.99), (1, 0.5), (2, 0.97)):
        pool.write_partition(i, random_actor(6, 4, i, 0.1), success_rate=rate)
    cmd = "star train --robot drv90l --budget 1KiB --partitions 4 --max-seconds 60 --out p"
    lines = standing(pool, 0.98, cmd)
    assert "3 of 4 partitions trained" in lines[0] and "mean 0.8200" in lines[0]
    assert "WARNING: 2 of 3 actors are below rho 0.98: 1: 0.500, 2: 0.970." in lines[0]
    retry = lines[2].strip()
    assert retry.startswith("star train --robot drv90l") and "--retrain 1 2" in retry
    assert retry.count("--max-seconds") == 1  # the pool's own limit replaced, not repeated
    for i in (1, 2):
        pool.write_partition(i, random_actor(6, 4, i, 0.1), success_rate=0.99)
    assert "every actor reaches rho 0.98" in standing(pool, 0.98, cmd)[0]
