"""The house's layout, read from the source: rooms, arrows pointing down, no circle, small files.

Every import between graph_opt's modules (at module level, inside functions and under
``TYPE_CHECKING`` alike) is an arrow of the house; the test reads them with :mod:`ast`, so a lazy
import cannot hide a circle.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / 'graph_opt'
MAX_LINES = 600


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob('*.py'))}


def _imported(path: Path, modules: dict[str, Path]) -> set[str]:
    """graph_opt modules imported anywhere in ``path`` (``from pkg import mod`` resolved)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f'{node.module}.{alias.name}' for alias in node.names]
        else:
            continue
        found.update(name for name in names if name in modules)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    graph = {name: _imported(path, modules) - {name} for name, path in modules.items()}
    # A package's __init__ is imported with any of its modules: not an arrow of its own.
    return {
        name: {m for m in deps if not name.startswith(m + '.')} for name, deps in graph.items()
    }


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_planted_circle() -> None:
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]
    assert _cycles({'a': {'b'}, 'b': set()}) == []


def test_no_circle_anywhere_in_the_house() -> None:
    assert _cycles(_graph()) == []


def test_rooms_point_down() -> None:
    """core <- (ros, replay, paper) <- plots <- commands: no arrow goes up a floor."""
    above = {
        'graph_opt.core': (
            'graph_opt.ros',
            'graph_opt.replay',
            'graph_opt.paper',
            'graph_opt.plots',
            'graph_opt.commands',
        ),
        'graph_opt.ros': ('graph_opt.paper', 'graph_opt.plots', 'graph_opt.commands'),
        'graph_opt.replay': ('graph_opt.paper', 'graph_opt.plots', 'graph_opt.commands'),
        'graph_opt.paper': (
            'graph_opt.ros',
            'graph_opt.replay',
            'graph_opt.plots',
            'graph_opt.commands',
        ),
        'graph_opt.plots': ('graph_opt.ros', 'graph_opt.commands'),
    }
    wrong = {
        name: sorted(d for d in deps if d.startswith(above[room]))
        for name, deps in _graph().items()
        for room in above
        if name.startswith(room) and any(d.startswith(above[room]) for d in deps)
    }
    assert wrong == {}


def test_no_loose_modules_at_the_package_root() -> None:
    loose = sorted(p.name for p in PACKAGE.glob('*.py'))
    assert loose == ['__init__.py', '__main__.py']


def test_every_file_at_most_600_lines_and_opening_with_what_it_holds() -> None:
    for path in PACKAGE.rglob('*.py'):
        text = path.read_text(encoding='utf-8')
        assert text.count('\n') <= MAX_LINES, f'{path.relative_to(PACKAGE)}: over {MAX_LINES}'
        assert ast.get_docstring(ast.parse(text)), f'{path.relative_to(PACKAGE)}: no docstring'
