"""YAML as the project reads its own files (launch files, scenarios): PyYAML's safe loader, with two changes.

- A key given twice in one mapping is an error, with its line. YAML says keys are unique, but PyYAML keeps the
  last: `links: all` then `links: [Car1-Car2]` ran two links without a word (a CLI probe, 23rd session). Keys
  merged in with `<<: *anchor` may still be overridden, as YAML's merge key intends.
- libyaml's parser (CSafeLoader) where PyYAML was built with it: the pure-Python one took 33 s for a 50 MB
  launch file. The constructor is Python either way, so both refuse the same documents.
"""
from __future__ import annotations

import yaml

_Base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class StrictLoader(_Base):
    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                if isinstance(key_node, yaml.ScalarNode):
                    key = self.construct_object(key_node)
                    try:
                        if key in seen:
                            raise yaml.constructor.ConstructorError(
                                "while reading a mapping", node.start_mark,
                                f"key {key!r} is given twice (first at line {seen[key].line + 1})",
                                key_node.start_mark)
                        seen[key] = key_node.start_mark
                    except TypeError:   # an unhashable key: the base constructor says so
                        pass
        return super().construct_mapping(node, deep=deep)


def load(text):
    """yaml.safe_load(text), refusing duplicate keys (yaml.YAMLError with a problem_mark, as safe_load's)."""
    return yaml.load(text, Loader=StrictLoader)
