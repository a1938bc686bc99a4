"""The one YAML reader for files that may come from strangers (scenarios, sweep specs).

``yaml.safe_load`` semantics (plain data only, nothing constructed or evaluated), and stricter:

* aliases (``*name``) are refused -- nine nested aliases in a 600-byte file expand to 10^9 nodes (the
  "billion laughs");
* so are duplicate keys in a mapping (YAML would silently keep the last);
* nesting deeper than :data:`MAX_DEPTH` levels (PyYAML composes recursively: a few hundred levels,
  about 1 kB of brackets, end in a RecursionError), sequences longer (and mappings larger) than :data:`MAX_SEQUENCE_ITEMS`
  and documents of more than :data:`MAX_NODES` nodes are refused as they are composed, before any
  of it is built into Python objects; the file readers cap a file at :data:`MAX_FILE_BYTES` first.
"""

from __future__ import annotations

from typing import Any

import yaml

#: the largest scenario, sweep or robustness file read, bytes (the shipped ones are under 4 kB)
MAX_FILE_BYTES = 1024 * 1024
#: the deepest nesting of mappings and sequences (a scenario needs 5; a sweep's inline base 7)
MAX_DEPTH = 32
#: the longest sequence (setpoints, wind windows, an axis's values), and the most keys in one mapping
MAX_SEQUENCE_ITEMS = 10_000
#: the most nodes (scalars, mappings, sequences) in one document
MAX_NODES = 200_000


class StrictLoader(yaml.SafeLoader):
    """``SafeLoader`` that refuses aliases, duplicate mapping keys, deep nesting, long sequences and
    huge documents (see the module docstring)."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, "aliases (*name) are not allowed here", event.start_mark)
        event = self.peek_event()
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise yaml.composer.ComposerError(None, None, f"more than {MAX_NODES} values in one file", event.start_mark)
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            if self._depth >= MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested more than {MAX_DEPTH} levels deep", event.start_mark
                )
            self._depth += 1
            try:
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1
        return super().compose_node(parent, index)

    def construct_yaml_int(self, node):
        try:
            return super().construct_yaml_int(node)
        except ValueError as e:  # e.g. over 4300 digits (Python's limit on converting text to int)
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"an integer of {len(node.value)} characters: {' '.join(str(e).split())[:80]}",
                node.start_mark,
            ) from None

    def compose_mapping_node(self, anchor):
        node = super().compose_mapping_node(anchor)
        if len(node.value) > MAX_SEQUENCE_ITEMS:
            raise yaml.composer.ComposerError(
                None, None, f"a mapping of {len(node.value)} keys; at most {MAX_SEQUENCE_ITEMS}", node.start_mark
            )
        for key_node, _ in node.value:  # `? [a, b]`: every key of these files is a name
            if not isinstance(key_node, yaml.ScalarNode):
                kind = "list" if isinstance(key_node, yaml.SequenceNode) else "mapping"
                raise yaml.composer.ComposerError(
                    None, None, f"a {kind} as a mapping key; keys are names", key_node.start_mark
                )
        return node

    def compose_sequence_node(self, anchor):
        node = super().compose_sequence_node(anchor)
        if len(node.value) > MAX_SEQUENCE_ITEMS:
            raise yaml.composer.ComposerError(
                None, None, f"a list of {len(node.value)} items; at most {MAX_SEQUENCE_ITEMS}", node.start_mark
            )
        return node

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                dup = key in seen
            except TypeError:  # an unhashable key: SafeConstructor reports it
                break
            if dup:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


StrictLoader.add_constructor("tag:yaml.org,2002:int", StrictLoader.construct_yaml_int)


def load(text: str) -> Any:
    """The data of one YAML document (raises ``yaml.YAMLError`` with a ``problem_mark``)."""
    return yaml.load(text, Loader=StrictLoader)  # noqa: S506 - StrictLoader is a SafeLoader


def compose(text: str):
    """The node tree of one YAML document (for line numbers), with the same refusals."""
    return yaml.compose(text, Loader=StrictLoader)
