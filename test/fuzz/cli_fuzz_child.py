"""The child process of test_fuzz_cli: hypothesis over one command, under a memory limit.

``python cli_fuzz_child.py TARGET EXAMPLES MEMORY_MB WORKDIR [BAG]`` limits its own address space
(``RLIMIT_AS``), then runs ``graph_opt.commands.entry_points.main`` in-process on ``EXAMPLES``
generated inputs (files of arbitrary bytes and structured-but-hostile content, argument values of
every kind) and checks each outcome: exit code 0 or 2, no traceback, exactly one ``error:`` line
when it is 2, and no ``nan`` / ``inf`` printed when it is 0. It prints the outcome counts as
JSON; a failing input is reported by hypothesis (exit code 1).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import resource
import sys
import warnings
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

NON_FINITE = re.compile(r'(?<![\w.])[-+]?(nan|inf|infinity)(?![\w])', re.IGNORECASE)

#: Numbers that have broken readers and numerics: huge, tiny, other scripts' digits...
NASTY = [
    '0',
    '-0',
    '1',
    '-1',
    '1e300',
    '-1e300',
    '1.7e308',
    '1e-320',
    '1e50',
    'nan',
    'inf',
    '-inf',
    '1_000',
    '+700',
    '\u0663',
    '\uff11',
    '0x10',
    '1e',
    '.',
    '',
    ' ',
    '9' * 30,
    '1e-3',
]
number = st.one_of(
    st.sampled_from(NASTY),
    st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.floats(-100, 100).map(lambda v: f'{v:.3f}'),
)
small = st.floats(-50, 50).map(lambda v: f'{v:.3f}')
positive_usual = st.sampled_from(['1', '10', '100', '0.5', '1e3', '0', '2.5'])
positive_odd = st.sampled_from(['1e300', '1e-300', '1e15', '1e12', '1e-12'])
separator = st.sampled_from(['\n'] * 12 + ['\r\n', '\r\n', '\u2028', '\x85', '\r', '\t'])


def rarely(usual: st.SearchStrategy[str], odd: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """``usual`` 39 times in 40, else ``odd`` (a file of a dozen lines is then clean about
    as often as not)."""
    return st.integers(0, 39).flatmap(lambda k: odd if k == 0 else usual)


@st.composite
def g2o_text(draw: st.DrawFn, clean: bool = False) -> str:
    """A small SE(2) g2o file: mostly valid lines with hostile values, some garbage; or
    (``clean``) a valid file, of degenerate shapes too (one vertex, no edges, disconnected)."""

    def rarely(
        usual: st.SearchStrategy[str], odd: st.SearchStrategy[str]
    ) -> st.SearchStrategy[str]:
        return usual if clean else st.integers(0, 9).flatmap(lambda k: odd if k == 0 else usual)

    n = draw(st.integers(1, 7))
    lines = []
    for i in range(n):
        values = [draw(rarely(small, number)) for _ in range(3)]
        vid = draw(rarely(st.just(str(i)), st.sampled_from(NASTY)))
        lines.append(f'VERTEX_SE2 {vid} ' + ' '.join(values))
    for _ in range(draw(st.integers(0, 9))):
        i, k = draw(st.integers(0, n - 1)), draw(rarely(st.integers(0, n - 1), st.just(n)))
        if i == k:
            k = (k + 1) % max(n, 2)
        measurement = [draw(rarely(small, number)) for _ in range(3)]
        a, b, c = (draw(rarely(positive_usual, st.one_of(positive_odd, number))) for _ in range(3))
        upper = [a, '0', '0', b, '0', c]
        lines.append(f'EDGE_SE2 {i} {k} ' + ' '.join(measurement + upper))
    if not clean and draw(st.integers(0, 3)) == 0:
        lines.append(f'FIX {draw(st.sampled_from(["0", "1", "9", "-1", "x"]))}')
    if not clean and draw(st.integers(0, 3)) == 0:
        lines.insert(draw(st.integers(0, len(lines))), draw(st.text(max_size=40)))
    if draw(st.integers(0, 5)) == 0:  # an edges-only file: poses chained
        lines = [line for line in lines if not line.startswith('VERTEX')]
    sep = draw(st.sampled_from(['\n', '\r\n']) if clean else separator)
    return sep.join(lines) + '\n'


@st.composite
def file_bytes(draw: st.DrawFn, text: st.SearchStrategy[str], clean: bool = False) -> bytes:
    """``text`` encoded, sometimes with arbitrary bytes spliced in, sometimes only bytes."""
    if clean:
        return draw(text).encode('utf-8')
    choice = draw(st.integers(0, 3))
    if choice == 0:
        return draw(st.binary(max_size=300))
    data = draw(text).encode('utf-8')
    if choice == 1 and data:
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.binary(min_size=1, max_size=8)) + data[at:]
    return data


@st.composite
def csv_text(draw: st.DrawFn, clean: bool = False) -> str:
    rows = ['id,x,y'] if draw(st.booleans()) else []
    value = small if clean else st.one_of(small, number)
    ids = st.sampled_from(['0', '1']) if clean else st.sampled_from(['0', '1', '2', 'a', ''])
    for _ in range(draw(st.integers(2 if clean else 0, 6))):
        rows.append(','.join([draw(ids), draw(value), draw(value)]))
    if not clean and draw(st.integers(0, 2)) == 0:
        rows.append(draw(st.text(max_size=30)))
    return '\n'.join(rows) + '\n'


@st.composite
def yaml_text(draw: st.DrawFn, clean: bool = False) -> str:
    if clean:
        return draw(
            st.sampled_from(
                [
                    '',
                    'node_spacing: 1e-1\n',
                    "criteria: ['D', 'A']\n",
                    'loop_closure_radius: 0\n',
                    '/**:\n  ros__parameters:\n    utility: absolute\n',
                    'odometry_information_se2: [1e3, 1e3, 1e4]\n',
                    'max_new_vertices_per_candidate: 5\n',
                ]
            )
        )
    names = [
        'node_spacing',
        'criteria',
        'odometry_information_se2',
        'loop_closure_radius',
        'utility',
        'max_coordinate',
        'max_information',
        'max_new_vertices_per_candidate',
        'loop_closure_min_id_gap',
        'nope',
    ]
    values = st.one_of(
        number,
        st.sampled_from(
            [
                'null',
                '{a: 1}',
                '[1, 2, 3]',
                '[true, false, true]',
                "['D', 'A']",
                '[[1]]',
                '"x"',
                '[1e-3, 1e50, 1]',
                '[' * 50 + ']' * 50,
            ]
        ),
    )
    body = ''.join(
        f'    {draw(st.sampled_from(names))}: {draw(values)}\n'
        for _ in range(draw(st.integers(0, 4)))
    )
    head = draw(
        st.sampled_from(
            ['/**:\n  ros__parameters:\n', 'utility_server:\n  ros__parameters:\n', '']
        )
    )
    if not head:
        body = body.replace('    ', '')
    if draw(st.integers(0, 3)) == 0:
        body += draw(st.text(max_size=40))
    return head + body


def option(name: str, values: st.SearchStrategy[str]) -> st.SearchStrategy[list[str]]:
    """``[]`` or ``[name, value]``."""
    return st.integers(0, 2).flatmap(
        lambda k: values.map(lambda v: [name, v]) if k == 0 else st.just([])
    )


count = st.one_of(
    st.sampled_from(['-1', '0', '1', '2', '3', 'x', '', '1.5', '999999999999', '\uff13', '+2']),
    st.integers(-3, 4).map(str),
)
few = st.sampled_from(['-1', '0', '1', '2', 'x', '1e3', '999999999999'])
frames = st.sampled_from(['local', 'rotated', 'adjoint'] * 3 + ['x'])
spectra = st.sampled_from(['anchored', 'nonzero'] * 3 + ['x'])


def common(draw: st.DrawFn) -> list[str]:
    return [*draw(option('--frame', frames)), *draw(option('--spectrum', spectra))]


def pytest_fail(name: str, argv: list[str]) -> None:
    raise AssertionError(f'{name} in the JSON of {argv}')


def run(argv: list[str], counts: Counter[str]) -> None:
    """``main(argv)`` with the outcome checks of the module's docstring."""
    from graph_opt.commands.entry_points import main

    out, err = io.StringIO(), io.StringIO()
    if os.environ.get('CLI_FUZZ_SHOW'):
        print(argv, file=sys.__stderr__)
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    stdout, stderr = out.getvalue(), err.getvalue()
    assert code in (0, 2), (code, argv, stderr[-2000:])
    assert 'Traceback' not in stderr, (argv, stderr[-3000:])
    if code == 2:
        errors = [line for line in stderr.splitlines() if 'error:' in line]
        assert len(errors) == 1, (argv, stderr[-2000:])
    else:
        if '--json' in argv:  # strict JSON: a non-finite number would not parse
            json.loads(stdout, parse_constant=lambda name: pytest_fail(name, argv))
        else:
            assert NON_FINITE.search(stdout) is None, (argv, stdout[-2000:])
    counts[f'rc{code}'] += 1
    if os.environ.get('CLI_FUZZ_SHOW'):
        print(code, stderr.strip()[-200:], file=sys.__stderr__)


def main_child() -> int:
    target, examples, memory_mb, workdir = (
        sys.argv[1],
        int(sys.argv[2]),
        int(sys.argv[3]),
        sys.argv[4],
    )
    bag = Path(sys.argv[5]) if len(sys.argv) > 5 else None
    limit = memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    warnings.simplefilter('ignore')
    work = Path(workdir)
    graph, candidates, params = work / 'g.g2o', work / 'c.csv', work / 'p.yaml'
    counts: Counter[str] = Counter()
    fuzz = settings(
        max_examples=examples,
        deadline=None,
        database=None,
        # the same examples every CI run (as fuzz_support.DERANDOMIZE), new ones elsewhere
        derandomize=os.environ.get('CI', '').lower() == 'true',
        suppress_health_check=list(HealthCheck),
    )

    def params_option(draw: st.DrawFn, hostile: str) -> list[str]:
        """``--params FILE`` (a hostile or a valid parameters file) or nothing."""
        if hostile not in ('params', 'options'):
            return []
        extra = draw(option('--params', st.just(str(params))))
        if extra:
            clean = hostile != 'params'
            params.write_bytes(draw(file_bytes(yaml_text(clean), clean)))
        return extra

    @st.composite
    def arguments(draw: st.DrawFn) -> list[str]:
        # One part of the input is hostile, the others are valid, so that each hostile
        # value meets the work it could break (and not only an earlier refusal).
        hostile = draw(st.sampled_from(['none', 'graph', 'graph', 'csv', 'params', 'options']))
        if target == 'arguments':
            hostile = 'options'
        good = hostile != 'graph'
        graph.write_bytes(draw(file_bytes(g2o_text(clean=good), clean=good)))
        opt = option if hostile == 'options' else (lambda name, values: st.just([]))
        num = count if hostile == 'options' else st.sampled_from(['1', '2', '3'])
        if target == 'criteria':
            method = draw(opt('--method', st.sampled_from(['sparse', 'dense', 'eigh', 'x'])))
            return [
                'criteria',
                str(graph),
                *common(draw),
                *method,
                *draw(st.sampled_from([[], ['--json'], ['--repair-information']])),
            ]
        if target == 'experiment':
            every = draw(opt('--every', count))
            info = draw(opt('--information', st.sampled_from(['recorded', 'constant', 'x'])))
            weights = draw(opt('--weights', st.sampled_from(['p', 'inf', 'x'])))
            flags = draw(
                st.sampled_from([[], ['--json'], ['--laplacian-only'], ['--until-first-loop']])
            )
            return ['experiment', str(graph), *common(draw), *every, *info, *weights, *flags]
        if target == 'agreement':
            return [
                'agreement',
                str(graph),
                *common(draw),
                *draw(opt('--batches', count)),
                *draw(opt('--candidates', count)),
                *draw(opt('--seed', count)),
            ]
        if target == 'score':
            source = draw(st.sampled_from(['random', 'csv']))
            extra = params_option(draw, hostile)
            crit = draw(
                option('--criteria', st.sampled_from(['D', 'D,A', 'T,E', 'x', ',', 'Etilde']))
            )
            util = draw(
                option('--utility', st.sampled_from(['gain', 'absolute', 'gain_per_metre', 'x']))
            )
            if source == 'csv':
                candidates.write_bytes(
                    draw(file_bytes(csv_text(hostile != 'csv'), hostile != 'csv'))
                )
                head = ['--candidates', str(candidates)]
            else:
                head = ['--random', draw(num), *draw(opt('--seed', count))]
            return [
                'score',
                str(graph),
                *head,
                *extra,
                *crit,
                *util,
                *draw(st.sampled_from([[], ['--json']])),
            ]
        if target == 'simulate':
            extra = params_option(draw, hostile)
            strategy = draw(
                option(
                    '--strategy',
                    st.sampled_from(['fim', 'laplacian', 'nearest', 'random', 'all', 'x']),
                )
            )
            return [
                'simulate',
                str(graph),
                *strategy,
                '--task',
                'revisit',
                '--decisions',
                draw(
                    st.sampled_from(['-1', '0', '1', '2', 'x'])
                    if hostile == 'options'
                    else st.sampled_from(['0', '1', '2'])
                ),
                *draw(opt('--seed', few)),
                *draw(opt('--revisits', few)),
                *draw(opt('--budget', st.sampled_from(['-1', '0', '1', '5', 'nan', '1e300']))),
                *extra,
                *draw(st.sampled_from([[], ['--json']])),
            ]
        if target == 'replay':
            assert bag is not None
            damaged = work / 'bag'
            import shutil

            shutil.rmtree(damaged, ignore_errors=True)
            shutil.copytree(bag, damaged)
            (mcap,) = damaged.glob('*.mcap')
            data = bytearray(mcap.read_bytes())
            how = draw(st.integers(0, 4))
            if how == 1:
                data = data[: draw(st.integers(0, len(data)))]
            elif how == 2:
                at = draw(st.integers(0, len(data) - 1))
                data[at] ^= draw(st.integers(1, 255))
            elif how == 3:
                (damaged / 'metadata.yaml').write_bytes(draw(st.binary(max_size=200)))
            elif how == 4:
                at = draw(st.integers(0, len(data)))
                data[at:at] = draw(st.binary(min_size=1, max_size=16))
            mcap.write_bytes(bytes(data))
            extra = params_option(draw, hostile)
            remap = draw(
                option(
                    '--topic-remap',
                    st.sampled_from(['a:=b', 'x', '/candidate_paths:=/candidate_path', ':=']),
                )
            )
            return ['replay', str(damaged), '--no-progress', *extra, *remap]
        if target == 'arguments':
            # Commands whose work is long (paper-table, paper-figures, demo) or live: their
            # arguments, and refusals that come before the work.
            which = draw(
                st.sampled_from(['paper-table', 'paper-figures', 'demo', 'replay', 'nope', ''])
            )
            if which == 'paper-table':
                return [
                    'paper-table',
                    draw(st.sampled_from(['nope', 'MITb'])),
                    *draw(
                        option(
                            '--every',
                            st.sampled_from(
                                ['0', '-1', 'x', 'a=b', 'garage=0', '3', 'garage=2,', '=']
                            ),
                        )
                    ),
                    *(['--json-dir', str(graph)] if draw(st.booleans()) else ['--frame', 'x']),
                ]
            if which == 'paper-figures':
                return [
                    'paper-figures',
                    str(graph),
                    *draw(
                        option(
                            '--every', st.sampled_from(['0', 'x', 'a=b', 'garage=-1', 'garage=2'])
                        )
                    ),
                ]
            if which == 'demo':
                return [
                    'demo',
                    str(work / 'missing.g2o'),
                    *draw(opt('--timeout', st.sampled_from(['-1', '0', 'nan', 'x', '1']))),
                    *draw(opt('--decisions', few)),
                    *draw(opt('--revisits', few)),
                ]
            if which == 'replay':
                return [
                    'replay',
                    str(work / 'missing'),
                    *draw(opt('--rate', st.sampled_from(['0', '-1', 'nan', 'x', '2']))),
                    *draw(
                        option('--wait-for-subscribers', st.sampled_from(['-1', 'nan', '0', 'x']))
                    ),
                ]
            return [which, *draw(st.lists(st.text(max_size=8), max_size=3))]
        raise SystemExit(f'unknown target {target}')

    @fuzz
    @given(arguments())
    def check(argv: list[str]) -> None:
        run(argv, counts)

    check()
    print(json.dumps(dict(counts)))
    return 0


if __name__ == '__main__':
    sys.exit(main_child())
