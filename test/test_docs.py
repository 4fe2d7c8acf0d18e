"""The README and docs/ cannot drift from the repository: links, images, modules and commands.

* every relative link and image in README.md and docs/*.md resolves (the file, and the heading
  when the link names one, by GitHub's anchor rule);
* every ``graph_opt/...`` path and every dotted ``graph_opt.x.y`` name in backticks names a file
  or a module (and, for a trailing attribute, a definition in it) that exists;
* every command shown in a fenced ``bash`` block of README.md parses: ``python -m graph_opt``
  lines by the real parser, the executables' lines with ``--help``, scripts by their existence.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from graph_opt.commands.entry_points import build_parser

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md')), REPO / 'bags' / 'README.md']
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)\)')
CODE = re.compile(r'`([^`\n]+)`')
FENCE = re.compile(r'^```(\w*)\n(.*?)^```', re.M | re.S)
EXECUTABLES = {'replay': 'replay', 'criteria': 'criteria', 'experiment': 'experiment'}


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r'[`*_]', lambda m: '_' if m.group(0) == '_' else '', heading.strip().lower())
    return re.sub(r'[^\w\- ]', '', text).replace(' ', '-')


def _anchors(page: Path) -> set[str]:
    text = FENCE.sub('', page.read_text(encoding='utf-8'))
    return {_anchor(m.group(1)) for m in re.finditer(r'^#+ (.+)$', text, re.M)}


def _prose(page: Path) -> str:
    return FENCE.sub('', page.read_text(encoding='utf-8'))


def test_anchor_rule() -> None:
    assert _anchor("The paper's Section V") == 'the-papers-section-v'
    assert _anchor('The ROS 2 node: `utility_server`') == 'the-ros-2-node-utility_server'
    assert _anchor('In the loop: does `laplacian` decide as `fim`?') == (
        'in-the-loop-does-laplacian-decide-as-fim'
    )


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_and_image_resolves(page: Path) -> None:
    broken = []
    for target in LINK.findall(_prose(page)):
        if re.match(r'[a-z]+:', target):
            continue
        path, _, anchor = target.partition('#')
        file = page if not path else (page.parent / path).resolve()
        if not file.exists():
            broken.append(target)
        elif anchor and file.suffix == '.md' and anchor not in _anchors(file):
            broken.append(target)
    assert broken == []


def _module_file(dotted: str) -> tuple[Path, list[str]] | None:
    """The longest module prefix of ``dotted`` and the attributes after it."""
    parts = dotted.split('.')
    for cut in range(len(parts), 0, -1):
        base = REPO.joinpath(*parts[:cut])
        for candidate in (base.with_suffix('.py'), base / '__init__.py'):
            if candidate.exists():
                return candidate, parts[cut:]
    return None


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_named_files_and_modules_exist(page: Path) -> None:
    missing = []
    for code in CODE.findall(page.read_text(encoding='utf-8')):
        for path in re.findall(r'(?<![\w./])graph_opt/[\w./]+', code):
            if not (REPO / path.rstrip('.')).exists():
                missing.append(path)
        for dotted in re.findall(r'(?<![\w/])graph_opt(?:\.\w+)+', code):
            found = _module_file(dotted)
            if found is None:
                missing.append(dotted)
                continue
            file, attributes = found
            if attributes and not re.search(
                rf'^\s*(?:def|class)\s+{attributes[0]}\b|^{attributes[0]}\b\s*[:=]',
                file.read_text(encoding='utf-8'),
                re.M,
            ):
                missing.append(dotted)
    assert missing == []


def _readme_commands() -> list[list[str]]:
    commands = []
    for language, block in FENCE.findall((REPO / 'README.md').read_text(encoding='utf-8')):
        if language not in ('bash', 'sh'):
            continue
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                commands.append(words)
    return commands


def test_readme_shows_commands() -> None:
    assert len(_readme_commands()) >= 10


@pytest.mark.parametrize('words', _readme_commands(), ids=lambda w: ' '.join(w)[:60])
def test_every_readme_command_parses(words: list[str]) -> None:
    program = Path(words[0]).name
    if program == 'bash':
        assert (REPO / words[1]).is_file()
        return
    if program.startswith('python') and words[1:3] == ['-m', 'graph_opt']:
        arguments = words[3:]
        parser = build_parser([arguments[0]])
        args = parser.parse_args(arguments)
        assert callable(args.run)
        with pytest.raises(SystemExit) as done:
            build_parser([arguments[0]]).parse_args([arguments[0], '--help'])
        assert done.value.code == 0
        return
    if program in EXECUTABLES:
        args = build_parser([EXECUTABLES[program]]).parse_args([EXECUTABLES[program], *words[1:]])
        assert callable(args.run)
        return
    # Other executables (the node): their own --help, from the venv, must succeed.
    executable = Path(sys.executable).parent / program
    assert executable.exists(), f'{program}: not installed by scripts/setup.sh'
    done = subprocess.run(
        [str(executable), '--help'], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
