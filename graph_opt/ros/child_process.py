"""A child process of the demo, its output in a log file, ended by its PID."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from graph_opt.core.base.errors import GraphOptError

#: How long a child process gets to end after SIGTERM before it is killed [s].
STOP_TIMEOUT = 10.0


class ChildProcess:
    """A process of the demo, its output in a log file, ended by its PID."""

    def __init__(self, name: str, command: list[str], log_path: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._log = log_path.open('w')
        try:
            self.process = subprocess.Popen(
                command, stdout=self._log, stderr=subprocess.STDOUT, env=os.environ.copy()
            )
        except OSError as exc:
            self._log.close()
            raise GraphOptError(f'cannot start {name} ({command[0]}): {exc.strerror}') from None

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    def check(self) -> None:
        """Raise if the process has ended.

        Raises
        ------
        GraphOptError
            Naming the process, its exit code, its last line of output and its log.
        """
        code = self.process.poll()
        if code is None:
            return
        lines = self.log_path.read_text(errors='replace').strip().splitlines()
        last = lines[-1] if lines else '(no output)'
        raise GraphOptError(
            f'{self.name} (pid {self.pid}) exited with code {code}: {last} (log: {self.log_path})'
        )

    def stop(self) -> int | None:
        """SIGTERM by PID, SIGKILL after :data:`STOP_TIMEOUT`; the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(STOP_TIMEOUT)
        self._log.close()
        return self.process.returncode
