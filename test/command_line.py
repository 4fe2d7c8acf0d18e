"""Running graph_opt's command line in-process from tests, as a user sees its refusals."""

from __future__ import annotations

import pytest

from graph_opt.commands.entry_points import main


def one_error_line(capsys: pytest.CaptureFixture[str], argv: list[str], prefix: str = '') -> str:
    """Run ``graph_opt argv``: exit 2 with one line on stderr, starting with ``prefix``, and no
    traceback; the line."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert 'Traceback' not in err[0]
    assert err[0].startswith(prefix), err[0]
    return err[0]
