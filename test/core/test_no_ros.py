"""The computation core never imports ROS: no rclpy, no *_msgs, no rosbags (STYLE habit 1)."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import graph_opt.core

CORE = Path(graph_opt.core.__file__).parent

_PROBE = """
import importlib, json, pkgutil, sys
import graph_opt.core as core
names = sorted(m.name for m in pkgutil.walk_packages(core.__path__, core.__name__ + '.'))
for name in names:
    importlib.import_module(name)
print(json.dumps({'imported': names, 'loaded': sorted(sys.modules)}))
"""


def _is_middleware(module: str) -> bool:
    top = module.split('.')[0]
    return top in ('rclpy', 'rosbags', 'rosidl_runtime_py', 'rclpy_message_converter') or (
        top.endswith('_msgs')
    )


def test_importing_every_core_module_loads_no_middleware() -> None:
    env = os.environ.copy()
    result = subprocess.run(
        [sys.executable, '-c', _PROBE], env=env, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    expected = {
        '.'.join(('graph_opt', 'core', *p.relative_to(CORE).with_suffix('').parts)).removesuffix(
            '.__init__'
        )
        for p in CORE.rglob('*.py')
        if p != CORE / '__init__.py'
    }
    assert set(report['imported']) == expected
    loaded = report['loaded']
    assert 'graph_opt.core.linalg.gauged' in loaded
    middleware = [m for m in loaded if _is_middleware(m)]
    assert middleware == [], f'the core pulled in {middleware}'
    # The SLAM back end and the trajectory tools load only when a map error is asked for.
    heavy = [m for m in loaded if m.split('.')[0] in ('gtsam', 'evo', 'pandas')]
    assert heavy == [], f'importing the core loaded {heavy}'
    outer = [
        m
        for m in loaded
        if m.startswith(('graph_opt.ros', 'graph_opt.replay', 'graph_opt.commands'))
    ]
    assert outer == [], f'the core imports the outer rooms: {outer}'


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


def test_no_core_source_file_imports_middleware() -> None:
    files = sorted(CORE.rglob('*.py'))
    assert len(files) >= 10
    offending = {
        str(path.relative_to(CORE)): bad
        for path in files
        if (bad := [m for m in _imports(path) if _is_middleware(m)])
    }
    assert offending == {}
    # and the plain-text check the style guide asks for, which also catches dynamic imports
    for path in files:
        text = path.read_text(encoding='utf-8')
        assert 'import rclpy' not in text and 'from rclpy' not in text, path
        assert "import_module('rclpy" not in text, path
