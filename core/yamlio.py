"""The one YAML reader for files that may come from strangers (scenarios, sweep specs).

``yaml.safe_load`` semantics (plain data only, nothing constructed or evaluated), and stricter:
aliases (``*name``) are refused -- nine nested aliases in a 600-byte file expand to 10^9 nodes (the
"billion laughs") -- and so are duplicate keys in a mapping (YAML would silently keep the last).
"""

from __future__ import annotations

from typing import Any

import yaml


class StrictLoader(yaml.SafeLoader):
    """``SafeLoader`` that refuses aliases and duplicate mapping keys."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, "aliases (*name) are not allowed here",
                                              event.start_mark)
        return super().compose_node(parent, index)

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


def load(text: str) -> Any:
    """The data of one YAML document (raises ``yaml.YAMLError`` with a ``problem_mark``)."""
    return yaml.load(text, Loader=StrictLoader)  # noqa: S506 - StrictLoader is a SafeLoader


def compose(text: str):
    """The node tree of one YAML document (for line numbers), with the same refusals."""
    return yaml.compose(text, Loader=StrictLoader)
