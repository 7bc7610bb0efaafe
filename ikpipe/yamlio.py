"""YAML read with limits: the one loader of robot files and parameter files.

``yaml.safe_load`` already refuses Python tags, but not what costs memory or time before any
schema sees the document: a huge text, nesting deep enough to exhaust Python's recursion, an alias
"bomb" (a few anchors each repeated a few times, expanding to billions of nodes as soon as anything
walks the result), and duplicate keys (YAML keeps the last one silently). :func:`load_yaml` refuses
each of them with an :class:`~ikpipe.errors.IkpipeError` that names the source and the problem.
"""

from __future__ import annotations

import re

from pathlib import Path

import yaml
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from .errors import IkpipeError
from .fileio import read_text_bounded

MAX_BYTES = 1_000_000
"""Largest YAML text read (bytes); the bundled robot files are about 1 kB, params.yaml a few kB."""

MAX_DEPTH = 64
"""Deepest nesting of mappings and sequences."""

MAX_ALIASES = 100
"""Most aliases (``*name``) in one document."""

MAX_NODES = 100_000
"""Most nodes of the document with every alias expanded (what a consumer walking it would see)."""

_MERGE_TAG = "tag:yaml.org,2002:merge"


class _Refused(yaml.YAMLError):
    """A limit or rule of this module broken while loading; the message says which."""


class _LimitedLoader(yaml.SafeLoader):
    """SafeLoader counting depth and aliases while composing, refusing duplicate keys while
    constructing. Pure Python on purpose: the C loader's composer cannot be limited."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def fetch_flow_collection_start(self, token_class):
        # the scanner looks ahead over every open bracket for a possible key: refuse deep flow
        # nesting here, before that look-ahead turns quadratic
        if self.flow_level >= MAX_DEPTH:
            raise _Refused(f"nesting deeper than {MAX_DEPTH} levels (line {self.line + 1})")
        super().fetch_flow_collection_start(token_class)

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _Refused(f"more than {MAX_ALIASES} aliases (*name); write the values out")
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            mark = self.peek_event().start_mark
            raise _Refused(f"nesting deeper than {MAX_DEPTH} levels (line {mark.line + 1})")
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                except TypeError:   # an unhashable key: the base class names it
                    continue
                if duplicate:
                    raise _Refused(f"duplicate key {key!r} (line {key_node.start_mark.line + 1}); "
                                   "keep one of them")
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _expanded_nodes(root) -> int:
    """Nodes of the graph under ``root`` counting each alias as a full copy (memoised: the graph
    of a bomb is small, its expansion is not); a cycle (``&a [*a]``) is refused."""
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()
    # iterative post-order walk: the depth is already bounded, but the walk must not recurse per alias
    stack = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if key in sizes:
            continue
        children = ([] if isinstance(node, ScalarNode) else
                    node.value if isinstance(node, SequenceNode) else [n for pair in node.value for n in pair])
        if children_done:
            open_nodes.discard(key)
            sizes[key] = min(1 + sum(sizes[id(c)] for c in children), MAX_NODES + 1)
            continue
        if key in open_nodes:
            raise _Refused("an alias refers to the node that contains it (a recursive structure)")
        open_nodes.add(key)
        stack.append((node, True))
        for child in children:
            if id(child) in open_nodes:
                raise _Refused("an alias refers to the node that contains it (a recursive structure)")
            stack.append((child, False))
    return sizes[id(root)]


# exponent floats without a dot or without an exponent sign (``1e-06``, ``1.0e9``, ``2.5E10``) are
# numbers, as in YAML 1.2 and DVC: ``dvc exp run --set-param`` writes small floats that way, and YAML
# 1.1's resolver would read them as strings; the exponent is required, so integers stay integers
_LimitedLoader.add_implicit_resolver("tag:yaml.org,2002:float",
                                     re.compile(r"^[-+]?[0-9][0-9_]*(\.[0-9_]*)?[eE][-+]?[0-9]+$"),
                                     list("-+0123456789"))


def load_yaml(text: str, source: str):
    """Parse ``text`` (one YAML document) like ``yaml.safe_load`` within this module's limits.

    IkpipeError naming ``source`` (a file name or an option) for invalid YAML, a text above
    MAX_BYTES, nesting above MAX_DEPTH, more than MAX_ALIASES aliases, more than MAX_NODES nodes
    once aliases are expanded, or a key repeated in a mapping.
    """
    size = len(text.encode("utf-8", errors="surrogatepass"))
    if size > MAX_BYTES:
        raise IkpipeError(f"{source}: {size:,} bytes of YAML, more than the {MAX_BYTES:,} allowed; "
                          "give a smaller file")
    loader = _LimitedLoader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        nodes = _expanded_nodes(root)
        if nodes > MAX_NODES:
            raise _Refused(f"more than {MAX_NODES:,} values once its aliases are expanded (an alias bomb?); "
                           "write the values out")
        return loader.construct_document(root)
    except _Refused as exc:
        raise IkpipeError(f"{source}: YAML refused: {exc}") from None
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())   # PyYAML's message spans lines; ours is one
        raise IkpipeError(f"{source}: not valid YAML ({detail}); fix the syntax") from None
    finally:
        loader.dispose()


def read_yaml_text(path: str | Path, what: str, *, missing: str = "give an existing file") -> str:
    """The text of the YAML file at ``path``, called ``what`` in messages (e.g. "params file"), at
    most MAX_BYTES of it read (:func:`ikpipe.fileio.read_text_bounded`: a device or pipe is refused);
    ``missing`` is the advice when it does not exist."""
    return read_text_bounded(path, what, MAX_BYTES, kind="a YAML file", missing=missing)


def load_yaml_file(path: str | Path, what: str, *, missing: str = "give an existing file"):
    """:func:`load_yaml` of :func:`read_yaml_text` (same arguments)."""
    return load_yaml(read_yaml_text(path, what, missing=missing), f"{what} {path}")
