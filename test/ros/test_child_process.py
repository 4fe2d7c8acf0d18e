"""The demos' child processes: waiting for a line of their output, stopping by PID."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from graph_opt.core.base.errors import GraphOptError
from graph_opt.ros.child_process import ChildProcess


def test_wait_for_output_returns_on_the_line_and_names_a_child_that_ended(tmp_path: Path) -> None:
    script = 'import sys, time; print("ready: now", flush=True); time.sleep(30)'
    child = ChildProcess('talker', [sys.executable, '-c', script], tmp_path / 'talker.log')
    try:
        child.wait_for_output('ready: ', 20.0)
    finally:
        child.stop()
    quiet = ChildProcess('quiet', [sys.executable, '-c', 'pass'], tmp_path / 'quiet.log')
    with pytest.raises(GraphOptError, match=r'quiet \(pid \d+\) exited with code 0'):
        quiet.wait_for_output('ready: ', 20.0)
    silent = [sys.executable, '-c', 'import time; time.sleep(30)']
    waiting = ChildProcess('silent', silent, tmp_path / 'silent.log')
    try:
        with pytest.raises(GraphOptError, match=r"silent \(pid \d+\) printed no 'ready:' within"):
            waiting.wait_for_output('ready: ', 0.3)
    finally:
        waiting.stop()
