"""A child process of the demo, its output in a log file, ended by its PID."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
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

    def wait_for_output(self, text: str, timeout: float) -> None:
        """Return once the process's log holds ``text``.

        Raises
        ------
        GraphOptError
            As :meth:`check` if the process ends first; naming the process, ``text`` and its
            log after ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        while text not in self.log_path.read_text(errors='replace'):
            self.check()
            if time.monotonic() > deadline:
                raise GraphOptError(
                    f'{self.name} (pid {self.pid}) printed no {text.strip()!r} within '
                    f'{timeout:g} s (log: {self.log_path})'
                )
            time.sleep(0.05)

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


def installed_executable(name: str, hint: str) -> Path:
    """graph_opt's executable ``name`` next to this Python (the venv's ``bin``), else where
    ``ros2 run`` finds it (``<prefix>/lib/graph_opt`` of ``AMENT_PREFIX_PATH``), else on
    ``PATH``.

    Raises
    ------
    GraphOptError
        None of them exists (the message ends with ``hint``).
    """
    places = [Path(sys.executable).parent / name]
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        places.append(Path(prefix) / 'lib' / 'graph_opt' / name)
    on_path = shutil.which(name)
    if on_path is not None:
        places.append(Path(on_path))
    for place in places:
        if place.is_file() and os.access(place, os.X_OK):
            return place
    raise GraphOptError(
        f'no {name} executable ({places[0]}, <AMENT_PREFIX_PATH>/lib/graph_opt, PATH): {hint}'
    )
