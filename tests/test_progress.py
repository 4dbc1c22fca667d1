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
