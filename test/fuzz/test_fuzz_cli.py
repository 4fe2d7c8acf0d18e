"""Every command of ``python -m graph_opt`` over hostile files and argument values.

Each target runs in a child process (:mod:`cli_fuzz_child`) that limits its own address space
(``RLIMIT_AS``, :data:`MEMORY_MB`) and runs hypothesis over
``graph_opt.commands.entry_points.main``: arbitrary and structured-but-hostile g2o files,
candidate CSVs, ``--params`` YAML, damaged bags, and argument values of every kind (negative
seeds, zero counts, huge numbers, other scripts' digits). Every outcome must be exit code 0 or
2, no traceback, one ``error:`` line for 2, no ``nan``/``inf`` printed for 0. A MemoryError
under the limit would fail the target.

Budgets: ``GRAPH_OPT_CLI_FUZZ_EXAMPLES`` (default per target below) in the default run; the
``slow`` variant runs ten times as many.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fuzz_support import count, report_counts  # noqa: F401 (autouse fixture)

CHILD = Path(__file__).with_name('cli_fuzz_child.py')
REPO = Path(__file__).resolve().parents[2]
#: The address-space limit of the child: numpy, scipy and matplotlib's imports take ~1 GB of
#: it; a command that tried to allocate the 7 TiB of a 1,000 km candidate would hit it.
MEMORY_MB = 3000
#: Examples per target in the default run (the cost of one example differs: replay reads a
#: bag, simulate runs four strategies).
BUDGET = {
    'criteria': 150,
    'experiment': 150,
    'score': 150,
    'arguments': 150,
    'agreement': 50,
    'simulate': 50,
    'replay': 100,
}


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A bag of the first scorings of mitb_growth (the child damages copies of it)."""
    sys.path.insert(0, str(REPO / 'test' / 'replay'))
    from bag_helpers import BAGS, recorded_messages

    from graph_opt.replay.bag_writer import BagRecorder

    bag = tmp_path_factory.mktemp('bag') / 'small'
    messages = recorded_messages(BAGS / 'mitb_growth')[:8]
    with BagRecorder(bag) as writer:
        for topic in dict.fromkeys(m.topic for m in messages):
            msgtype = next(m.msgtype for m in messages if m.topic == topic)
            writer.add_topic(topic, msgtype, latched=True)
        for m in messages:
            writer.write_raw(m.topic, m.timestamp_ns, m.rawdata)
    return bag


def run_child(target: str, examples: int, workdir: Path, bag: Path) -> dict[str, int]:
    done = subprocess.run(
        [
            sys.executable,
            str(CHILD),
            target,
            str(examples),
            str(MEMORY_MB),
            str(workdir),
            str(bag),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=REPO,
        env={**os.environ, 'PYTHONWARNINGS': 'ignore'},
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-6000:]
    outcomes: dict[str, int] = json.loads(done.stdout.strip().splitlines()[-1])
    for outcome, n in outcomes.items():
        for _ in range(n):
            count(f'cli:{target}', outcome)
    return outcomes


def budget(target: str, factor: int = 1) -> int:
    """Examples for ``target``: ``GRAPH_OPT_CLI_FUZZ_EXAMPLES`` or its default, times
    ``factor``."""
    return int(os.environ.get('GRAPH_OPT_CLI_FUZZ_EXAMPLES', BUDGET[target])) * factor


@pytest.mark.timeout(900)
@pytest.mark.parametrize('target', sorted(BUDGET))
def test_every_command_exits_0_or_2_in_one_line(
    target: str, tmp_path: Path, small_bag: Path
) -> None:
    outcomes = run_child(target, budget(target), tmp_path, small_bag)
    assert sum(outcomes.values()) >= 1
    if target not in ('arguments', 'replay'):
        # the inputs are hostile, not hopeless: some are answered
        assert outcomes.get('rc0', 0) > 0, outcomes


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize('target', sorted(BUDGET))
def test_every_command_exits_0_or_2_in_one_line_long(
    target: str, tmp_path: Path, small_bag: Path
) -> None:
    run_child(target, budget(target, 10), tmp_path, small_bag)
