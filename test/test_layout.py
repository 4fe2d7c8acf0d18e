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


#: The floors of the house, bottom first: a module may import its own room and rooms below.
FLOORS: tuple[tuple[str, ...], ...] = (
    ('graph_opt.core',),
    ('graph_opt.ros', 'graph_opt.paper'),
    ('graph_opt.replay',),
    ('graph_opt.plots',),
    ('graph_opt.commands',),
)

#: The core's rooms, bottom first (rooms on one floor do not import each other).
CORE_ROOMS: tuple[tuple[str, ...], ...] = (
    ('base',),
    ('graph', 'grid'),
    ('linalg',),
    ('information',),
    ('criteria',),
    ('scoring', 'growth'),
    ('loop',),
)


def _level(name: str, floors: tuple[tuple[str, ...], ...], prefix: str = '') -> tuple[int, str]:
    if name in ('graph_opt', 'graph_opt.__main__'):
        return len(floors), name
    for level, rooms in enumerate(floors):
        for room in rooms:
            full = prefix + room
            if name == full or name.startswith(full + '.'):
                return level, full
    raise AssertionError(f'{name} is in no room of the house')


def _up_arrows(
    graph: dict[str, set[str]], floors: tuple[tuple[str, ...], ...], prefix: str = ''
) -> dict[str, list[str]]:
    """Imports of a module from a room above its own, or from another room of its floor."""
    wrong: dict[str, list[str]] = {}
    for name, deps in graph.items():
        if not name.startswith(prefix) or name == prefix.rstrip('.'):
            continue
        level, room = _level(name, floors, prefix)
        for dep in deps:
            if not dep.startswith(prefix) or dep == prefix.rstrip('.'):
                continue
            dep_level, dep_room = _level(dep, floors, prefix)
            if dep_level > level or (dep_level == level and dep_room != room):
                wrong.setdefault(name, []).append(dep)
    return {name: sorted(deps) for name, deps in wrong.items()}


def test_up_arrow_finder_finds_a_planted_arrow() -> None:
    graph = {'graph_opt.core.base.errors': {'graph_opt.core.loop.backend'}}
    assert _up_arrows(graph, CORE_ROOMS, 'graph_opt.core.') == {
        'graph_opt.core.base.errors': ['graph_opt.core.loop.backend']
    }
    sideways = {'graph_opt.core.growth.growth': {'graph_opt.core.scoring.candidates'}}
    assert _up_arrows(sideways, CORE_ROOMS, 'graph_opt.core.') != {}


def test_rooms_point_down() -> None:
    """core <- (ros, paper) <- replay <- plots <- commands: no arrow goes up a floor."""
    assert _up_arrows(_graph(), FLOORS) == {}


def test_core_rooms_point_down() -> None:
    """base <- graph <- linalg <- information <- criteria <- (scoring, growth) <- loop."""
    assert _up_arrows(_graph(), CORE_ROOMS, 'graph_opt.core.') == {}


def test_every_core_module_lives_in_a_room() -> None:
    core = PACKAGE / 'core'
    assert sorted(p.name for p in core.glob('*.py')) == ['__init__.py']
    rooms = sorted(p.name for p in core.iterdir() if p.is_dir() and p.name != '__pycache__')
    assert rooms == sorted(room for floor in CORE_ROOMS for room in floor)
    for room in rooms:
        init = core / room / '__init__.py'
        assert 'May import:' in (ast.get_docstring(ast.parse(init.read_text())) or ''), room


def test_no_loose_modules_at_the_package_root() -> None:
    loose = sorted(p.name for p in PACKAGE.glob('*.py'))
    assert loose == ['__init__.py', '__main__.py']


def test_every_file_at_most_600_lines_and_opening_with_what_it_holds() -> None:
    for path in PACKAGE.rglob('*.py'):
        text = path.read_text(encoding='utf-8')
        assert text.count('\n') <= MAX_LINES, f'{path.relative_to(PACKAGE)}: over {MAX_LINES}'
        assert ast.get_docstring(ast.parse(text)), f'{path.relative_to(PACKAGE)}: no docstring'
