"""The one YAML loader of graph_opt: parameters files and rosbag2 ``metadata.yaml``.

PyYAML's ``safe_load`` builds no objects, but it still expands aliases (a few hundred bytes of
nested ``*a`` references grow to gigabytes: an "alias bomb"), takes the last of two equal keys
without a word, and recurses once per nesting level. :func:`load_yaml` reads the files graph_opt
is given within fixed bounds instead, and refuses what is outside them with one line naming the
file (and the line):

* aliases are refused (``*name``): ROS 2 parameter files cannot use them (rcl's parser refuses
  them too) and rosbag2 never writes them;
* a key repeated in one mapping is refused, naming both lines;
* nesting deeper than :data:`MAX_YAML_DEPTH` and files over :data:`MAX_YAML_BYTES` are refused
  before the parser recurses or allocates;
* offending text is quoted to at most :data:`QUOTE_CHARS` characters.

Floats follow YAML 1.2's core schema, as ROS 2 parameter files do: ``1e-3`` is a number (PyYAML's
YAML 1.1 wants ``1.0e-3``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from graph_opt.core.base.errors import ParseError

#: Largest YAML file read [bytes] (a parameters file is a few KB; the ``metadata.yaml`` of a bag
#: with a thousand topics about 1 MB).
MAX_YAML_BYTES = 16 * 1024 * 1024

#: Deepest nesting of mappings and sequences (parameter files nest three levels: node,
#: ``ros__parameters``, value; rosbag2 metadata six).
MAX_YAML_DEPTH = 32

#: Most characters of the input quoted in a refusal.
QUOTE_CHARS = 80


def quoted(text: object, limit: int = QUOTE_CHARS) -> str:
    """``repr(text)`` cut to ``limit`` characters (with ``...`` when cut), for one-line errors.

    Examples
    --------
    >>> quoted('abc')
    "'abc'"
    >>> len(quoted('x' * 10_000))
    80
    """
    shown = repr(text)
    return shown if len(shown) <= limit else shown[: limit - 3] + '...'


def _loader_class() -> type:
    """A :class:`yaml.SafeLoader` that refuses aliases, repeated keys and deep nesting."""
    import yaml
    from yaml.events import AliasEvent, CollectionStartEvent

    class Refused(yaml.YAMLError):
        def __init__(self, line: int | None, reason: str) -> None:
            super().__init__(reason)
            self.line = line
            self.reason = reason

    class Loader(yaml.SafeLoader):
        refused = Refused

        def __init__(self, stream: str) -> None:
            super().__init__(stream)
            self.depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            event = self.peek_event()
            line = int(event.start_mark.line) + 1
            if isinstance(event, AliasEvent):
                raise Refused(line, f'YAML alias *{str(event.anchor)[:40]} refused (no aliases)')
            if isinstance(event, CollectionStartEvent):
                self.depth += 1
                if self.depth > MAX_YAML_DEPTH:
                    raise Refused(line, f'nested more than {MAX_YAML_DEPTH} levels deep')
                try:
                    return super().compose_node(parent, index)
                finally:
                    self.depth -= 1
            return super().compose_node(parent, index)

        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            if isinstance(node, yaml.MappingNode):
                seen: dict[Any, int] = {}
                for key_node, _ in node.value:
                    key = self.construct_object(key_node, deep=True)
                    line = int(key_node.start_mark.line) + 1
                    try:
                        first = seen.get(key)
                    except TypeError:  # an unhashable key: the base class refuses it
                        continue
                    if first is not None:
                        raise Refused(
                            line, f'duplicate key {quoted(key, 60)} (first at line {first})'
                        )
                    seen[key] = line
            return super().construct_mapping(node, deep=deep)

    Loader.add_implicit_resolver(
        'tag:yaml.org,2002:float',
        re.compile(r'^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$'),
        list('-+0123456789.'),
    )
    return Loader


_LOADER: type | None = None


def loads_yaml(text: str, source: str) -> Any:
    """The document of YAML ``text`` read from ``source`` (named in errors).

    Raises
    ------
    ParseError
        Not YAML, an alias, a repeated key, nesting beyond :data:`MAX_YAML_DEPTH` (naming
        ``source`` and the line).

    Examples
    --------
    >>> loads_yaml('a: 1e-3\\nb: [1, 2]', 'p.yaml')
    {'a': 0.001, 'b': [1, 2]}
    >>> loads_yaml('a: &x [1]\\nb: *x', 'p.yaml')
    Traceback (most recent call last):
    ...
    graph_opt.core.base.errors.ParseError: p.yaml:2: YAML alias *x refused (no aliases)
    >>> loads_yaml('a: 1\\nb: "\\x00"', 'p.yaml')  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    graph_opt.core.base.errors.ParseError: p.yaml:2: not YAML: unacceptable character #x0000...
    >>> loads_yaml('a: 1\\na: 2', 'p.yaml')
    Traceback (most recent call last):
    ...
    graph_opt.core.base.errors.ParseError: p.yaml:2: duplicate key 'a' (first at line 1)
    """
    import yaml

    depth = nesting_depth(text)
    if depth > MAX_YAML_DEPTH:
        raise ParseError(
            source, None, f'not YAML: nested {depth} levels deep (at most {MAX_YAML_DEPTH})'
        )
    global _LOADER
    if _LOADER is None:
        _LOADER = _loader_class()
    loader = None
    try:
        loader = _LOADER(text)  # checks the characters: a ReaderError
        return loader.get_single_data()
    except _LOADER.refused as exc:  # type: ignore[attr-defined]
        raise ParseError(source, exc.line, exc.reason) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        line = None if mark is None else int(mark.line) + 1
        if isinstance(exc, yaml.reader.ReaderError):
            line = text.count('\n', 0, exc.position) + 1
        problem = getattr(exc, 'problem', None) or (str(exc).splitlines() or ['?'])[0]
        raise ParseError(source, line, f'not YAML: {str(problem)[:QUOTE_CHARS]}') from None
    except RecursionError:
        raise ParseError(source, None, 'not YAML: nested too deeply') from None
    except (ValueError, OverflowError) as exc:  # a scalar out of range (a date, a huge int)
        raise ParseError(source, None, f'not YAML: {str(exc)[:QUOTE_CHARS]}') from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: str | Path) -> Any:
    """The document of the YAML file ``path``, read within the bounds of this module.

    Raises
    ------
    ParseError
        It cannot be read, is larger than :data:`MAX_YAML_BYTES`, is not UTF-8, or as
        :func:`loads_yaml`.
    """
    from graph_opt.core.graph.io import decode_text

    source = str(path)
    try:
        with Path(path).open('rb') as stream:
            data = stream.read(MAX_YAML_BYTES + 1)
    except OSError as exc:
        raise ParseError(source, None, f'cannot read: {exc.strerror or exc}') from None
    if len(data) > MAX_YAML_BYTES:
        raise ParseError(source, None, f'larger than {MAX_YAML_BYTES} bytes')
    return loads_yaml(decode_text(data, source), source)


def nesting_depth(text: str) -> int:
    """Deepest flow nesting (``[`` / ``{``) or count of indentation levels of ``text``, counted
    without parsing, so that a hostile file cannot drive the parser deep.

    Examples
    --------
    >>> nesting_depth('a: [[1], {b: [2]}]')
    3
    """
    depth = deepest = 0
    for char in text:
        if char in '[{':
            depth += 1
            deepest = max(deepest, depth)
        elif char in ']}':
            depth = max(0, depth - 1)
    indents = {len(line) - len(line.lstrip(' ')) for line in text.split('\n') if line.strip()}
    return max(deepest, len(indents))
