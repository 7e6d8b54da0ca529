"""Progress: a bar only on a terminal; in a log, a plain line every few seconds, no ``\\r``."""
from __future__ import annotations

import io
import os
import subprocess
import sys

from posebench.progress import LogProgress, progress_bar


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_log_progress_prints_lines_at_the_interval_never_carriage_returns():
    buf = io.StringIO()
    bar = progress_bar(range(5), desc="run", unit="frame", file=buf)
    assert isinstance(bar, LogProgress)
    bar.interval = 0.0            # every update
    bar.set_postfix(failures=1)
    assert list(bar) == [0, 1, 2, 3, 4]
    lines = buf.getvalue().splitlines()
    assert len(lines) == 5 and "\r" not in buf.getvalue()
    assert lines[-1].startswith("run: 5/5 frames (100%)") and lines[-1].endswith("failures=1")
    # the default interval: nothing for a quick run
    buf2 = io.StringIO()
    for _ in progress_bar(range(1000), desc="quick", file=buf2):
        pass
    assert buf2.getvalue() == ""


def test_quiet_shows_nothing_and_a_terminal_gets_tqdm():
    buf = io.StringIO()
    bar = progress_bar(total=3, desc="q", enabled=False, file=buf)
    bar.interval = 0.0
    for _ in range(3):
        bar.update()
    assert buf.getvalue() == ""
    tty = _Tty()
    bar = progress_bar(range(3), desc="tty", file=tty)
    assert type(bar).__module__.startswith("tqdm")
    list(bar)
    bar.close()
    assert "\r" in tty.getvalue()


def test_synth_cli_in_a_log_writes_lines_not_a_bar(tmp_path):
    env = dict(os.environ, POSEBENCH_PROGRESS_SECONDS="0")
    r = subprocess.run([sys.executable, "-m", "posebench", "synth", str(tmp_path / "d"),
                        "--videos", "1", "--frames", "2", "--categories", "mug"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("synth wild/test:")]
    assert lines and lines[-1].startswith("synth wild/test: 2/2 frames (100%)")
