"""Progress lines: elapsed time, the time left at most, which partition."""

import io

from star.progress import ProgressBar, clock


def test_clock():
    assert clock(0) == "0:00" and clock(75.4) == "1:15" and clock(3 * 3600 + 62) == "3:01:02"


def test_progress_line_has_label_elapsed_and_time_left():
    buf = io.StringIO()
    bar = ProgressBar(100, stream=buf, label="partition 7, PPO:")
    bar.t0 -= 30.0  # 30 s into a 100-iteration run, a quarter done
    bar.update(25, "success 0.5", force=True)
    line = buf.getvalue().strip()
    assert line.startswith("[#####---------------] partition 7, PPO: 25 success 0.5")
    assert "(0:30, at most 1:30 left)" in line
    bar.update(100, "done", force=True)
    assert buf.getvalue().splitlines()[-1].endswith("(0:30)")  # nothing left to estimate


def test_star_train_estimates_its_wall_time_up_front(capsys):
    from types import SimpleNamespace

    from star.learning.pool_run import announce as _announce
    from star.learning.spec import TransferSpec

    spec = SimpleNamespace(
        trainer="ppo",
        ppo=SimpleNamespace(max_seconds=600.0),
        fk=SimpleNamespace(max_seconds=0, batch_size=4096),
    )
    _announce(spec, 128, 1, None)  # 128 x 600 s from scratch: 21 h 20 min at most
    assert "at most about 21 h 20 min with 1 worker(s)" in capsys.readouterr().err
    # 2 seeds x 600 s + 126 turned at 3-5 s (+ 60 s fine-tunes at most), over 2 workers
    _announce(spec, 128, 2, TransferSpec(fine_tune_seconds=60.0))
    err = capsys.readouterr().err
    assert "2 seed(s) in full" in err and "126 turned" in err
    assert "about 13 min-15 min if few need a fine-tune, at most 1 h 18 min if all do" in err
    # the same with 8 of them in their family's window: 12,000 FK steps (66 s) + 60 s PPO
    fam = TransferSpec(fine_tune_seconds=60.0, family_fk_steps=12_000)
    _announce(spec, 128, 2, fam, family=8)
    err = capsys.readouterr().err
    assert "8 trained in their arm family's joint-1 window (FK, about 66 s here" in err
    assert "118 turned" in err and "about 21 min-23 min if few need a fine-tune" in err
    # at the FK trainer's default 1,024 tasks a step: 8,000 steps in 23 s
    spec.fk = SimpleNamespace(max_seconds=0, batch_size=1024)
    _announce(spec, 128, 2, TransferSpec(fine_tune_seconds=60.0), family=8)
    assert "(FK, about 23 s here" in capsys.readouterr().err
    # seeds by FK first: 20,000 steps (110 s) more each
    spec.fk = SimpleNamespace(max_seconds=600.0, max_steps=20_000, batch_size=4096)
    _announce(spec, 128, 2, TransferSpec(fine_tune_seconds=60.0, seed_trainer="fk+ppo"))
    assert "2 seed(s) in full (up to 710 s each)" in capsys.readouterr().err
    _announce(spec, 1, 1, None)  # one partition: its own progress bar says enough
    assert capsys.readouterr().err == ""


def test_the_pace_waits_for_a_tenth_of_the_run(capsys):
    """No "to go" from the first few (slow) actors of a long run; then the pace since the
    first one."""
    from types import SimpleNamespace

    from star.learning.keys import ActorKey
    from star.learning.store import ResultStore

    pool = SimpleNamespace(P=100, finished=lambda: [])
    store = ResultStore(pool, 0.0, 100, set())
    res = {"success_rate": 0.99, "train_seconds": 600.0}
    store.stored = [60.0, 600.0, 1200.0]  # three seeds, ten minutes apart
    store._report(ActorKey(2), res)
    err = capsys.readouterr().err
    assert "20:00 so far" in err and "to go" not in err
    store.stored = [60.0 + 10.0 * i for i in range(10)]  # then one every 10 s
    store._report(ActorKey(9), res)
    assert "about 15:00 to go at the recent pace" in capsys.readouterr().err
