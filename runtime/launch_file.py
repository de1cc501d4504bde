"""Launch files: parse and validate the YAML into NodeSpecs (pure; runtime/launcher.py runs them).

    master: auto            # auto (default): start a master unless one answers; false: expect one
    x_anything: ...         # keys starting x_ are yours: YAML anchors shared by nodes (x_defaults: &d {...})
    env: {KEY: value}       # extra environment for every node
    links: all              # the graph's links, once: given to every node that takes links and sets none
    scenario: FILE          # the graph's world, once: given to every node that takes a scenario and sets
                            # none (null or absent: the shipped crossroad); `scenario:=FILE` on the command
                            # line moves the whole graph to another layout
    nodes:
      - node: scar          # the node type (runtime/registry.py)
        name: scar          # unique; default = the node type
        params: {key: value}
        remap: {/from: /to}
        respawn: false      # restart it when it crashes (exit code other than 0 and 2)
        respawn_delay: 1.0  # first delay; doubled after each crash in a row, up to respawn_max_delay
        respawn_max: 10     # give up after this many crashes in a row (0 = never give up)
        respawn_max_delay: 30.0
        respawn_reset_s: 10.0  # a run at least this long resets the delay and the count
        required: false     # if it ends, the whole launch ends
        stop_timeout: 1.2   # seconds from SIGTERM to SIGKILL at shutdown (ROS 2 launch's sigterm_timeout);
                            # default 1.2 s, 10 s for a recorder (it finishes its bag)
    A node's `workers: N` parameter (scar, channel) runs N processes sharing its links
    (runtime/sharding.py), e.g. `somv2v launch crossroad channel.workers:=3`.
"""
from __future__ import annotations

import re

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from somv2v import yaml_load
from somv2v.errors import SomError

from .params import ParamError, parse_assignments
from .registry import NODE_TYPES

TOP_KEYS = {"master", "env", "nodes", "links", "scenario"}
NODE_KEYS = {"node", "name", "params", "remap", "respawn", "respawn_delay", "respawn_max", "respawn_max_delay",
             "respawn_reset_s", "required", "stop_timeout"}
STOP_TIMEOUT_S = {"recorder": 10.0}   # by node type; others DEFAULT_STOP_TIMEOUT_S
DEFAULT_STOP_TIMEOUT_S = 1.2


class LaunchError(SomError):
    pass


@dataclass
class NodeSpec:
    name: str
    node: str
    params: dict = field(default_factory=dict)
    remap: dict = field(default_factory=dict)
    respawn: bool = False
    respawn_delay: float = 1.0
    required: bool = False
    respawn_max: int = 10
    respawn_max_delay: float = 30.0
    respawn_reset_s: float = 10.0
    stop_timeout: float = DEFAULT_STOP_TIMEOUT_S   # SIGTERM -> SIGKILL at shutdown


@dataclass
class LaunchSpec:
    path: str
    nodes: list
    master: str = "auto"
    env: dict = field(default_factory=dict)
    links: object = None   # top-level `links:` (all or a list), or None
    scenario: str | None = None   # top-level `scenario:` (a scenario file), or None


def _fail(path, what):
    raise LaunchError(f"launch file {path}: {what}")


NODE_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_\-]*")


def parse_launch(text: str, path: str = "<string>") -> LaunchSpec:
    try:
        doc = yaml_load.load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        # PyYAML's ReaderError (a NUL, a pasted ESC) has no `problem`, and its str() ends in a second line
        # '  in "<unicode string>", position N' (a launch review): the first line only
        what = str(getattr(exc, "problem", None) or exc).strip().splitlines()
        _fail(path, f"not valid YAML{where}: {what[0] if what else type(exc).__name__}")
    if not isinstance(doc, dict):
        _fail(path, "expected a mapping with a `nodes:` list at the top")
    # `x_...` keys are the user's own, as docker compose's `x-` fields: a place for YAML anchors shared by
    # several nodes (`x_defaults: &d {...}`), which were refused (a fault probe, 22nd session)
    unknown = {k for k in set(doc) - TOP_KEYS if not (isinstance(k, str) and k.startswith("x_"))}
    if unknown:
        _fail(path, f"unknown top-level key(s) {sorted(map(str, unknown))}; allowed: {sorted(TOP_KEYS)} "
                    f"(and x_... of your own)")
    master = doc.get("master", "auto")
    if master is False:
        master = "false"
    if master not in ("auto", "false"):
        _fail(path, f"master: {master!r} should be auto or false")
    env = doc.get("env") or {}
    if not isinstance(env, dict):
        _fail(path, "env: should be a mapping of NAME: value")
    links = doc.get("links")
    if links is not None and links != "all" and not (isinstance(links, list) and links
                                                      and all(isinstance(x, str) for x in links)):
        _fail(path, f"links: {links!r} should be all or a list of link names")
    scenario = doc.get("scenario")
    if scenario is not None and (not isinstance(scenario, str) or not scenario):
        _fail(path, f"scenario: {scenario!r} should be the path of a scenario file")
    nodes_doc = doc.get("nodes")
    if not isinstance(nodes_doc, list) or not nodes_doc:
        _fail(path, "nodes: should be a non-empty list")
    nodes, names = [], set()
    for i, nd in enumerate(nodes_doc):
        where = f"nodes[{i}]"
        if not isinstance(nd, dict):
            _fail(path, f"{where}: should be a mapping with at least `node:`")
        unknown = set(nd) - NODE_KEYS
        if unknown:
            _fail(path, f"{where}: unknown key(s) {sorted(map(str, unknown))}; allowed: {sorted(NODE_KEYS)}")
        ntype = nd.get("node")
        if ntype not in NODE_TYPES:
            _fail(path, f"{where}: node: {ntype!r} is not a node type; known: {', '.join(sorted(NODE_TYPES))}")
        name = nd.get("name", ntype)
        # a word as ROS 2 node names are (letters, digits, _; and -): `mon.v2` was taken, and then no
        # `NODE.key:=v` override could reach it, the dot being the separator (a launch review)
        if not isinstance(name, str) or not NODE_NAME_RE.fullmatch(name):
            _fail(path, f"{where}: name: {name!r} should be a word of letters, digits, _ and -")
        if name in names:
            _fail(path, f"{where}: name {name!r} is used twice")
        names.add(name)
        params = nd.get("params") or {}
        remap = nd.get("remap") or {}
        if not isinstance(params, dict):
            _fail(path, f"{where} ({name}): params: should be a mapping")
        if not isinstance(remap, dict) or not all(isinstance(k, str) and k.startswith("/") and isinstance(v, str)
                                                  and v.startswith("/") for k, v in remap.items()):
            _fail(path, f"{where} ({name}): remap: should map /topic: /other_topic")
        for key in ("respawn", "required"):
            if not isinstance(nd.get(key, False), bool):
                _fail(path, f"{where} ({name}): {key}: should be true or false")
        numbers = {}
        for key, default in (("respawn_delay", 1.0), ("respawn_max_delay", 30.0), ("respawn_reset_s", 10.0),
                             ("stop_timeout", STOP_TIMEOUT_S.get(ntype, DEFAULT_STOP_TIMEOUT_S))):
            v = nd.get(key, default)
            # finite: a delay of .nan printed "restart in nan s" and never restarted (a probe, twentieth session)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                _fail(path, f"{where} ({name}): {key}: should be a finite number of seconds >= 0")
            numbers[key] = float(v)
        rmax = nd.get("respawn_max", 10)
        if not isinstance(rmax, int) or isinstance(rmax, bool) or rmax < 0:
            _fail(path, f"{where} ({name}): respawn_max: should be an integer >= 0 (0 = no limit)")
        nodes.append(NodeSpec(name, ntype, dict(params), dict(remap), nd.get("respawn", False),
                              numbers["respawn_delay"], nd.get("required", False), rmax,
                              numbers["respawn_max_delay"], numbers["respawn_reset_s"], numbers["stop_timeout"]))
    return LaunchSpec(path, nodes, master, {str(k): str(v) for k, v in env.items()}, links, scenario)


def load_launch(path) -> LaunchSpec:
    p = Path(path)
    if not p.is_file():
        # a bare name (or launch/NAME from another directory) finds the shipped file: `somv2v launch crossroad`
        shipped = Path(__file__).resolve().parent.parent / "launch" / (p.name if p.suffix else p.name + ".yaml")
        if p.parent in (Path("."), Path("launch")) and shipped.is_file():
            p = shipped
        else:
            raise LaunchError(f"launch file {path}: no such file")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:   # unreadable, or not text
        raise LaunchError(f"launch file {p}: cannot read it as text: {exc}") from None
    return parse_launch(text, str(p))


def apply_overrides(spec: LaunchSpec, args: list[str]) -> LaunchSpec:
    """Command-line overrides: NODE.key:=v (one node), key:=v (every node whose entry sets key), /a:=/b, NODE./a:=/b."""
    by_name = {n.name: n for n in spec.nodes}
    for arg in args:
        key, sep, value = arg.partition(":=")
        target = None
        if "." in key.split("/")[0] and not key.startswith("/"):
            target, _, key = key.partition(".")
            if target not in by_name:
                raise LaunchError(f"override {arg!r}: no node named {target!r} in {spec.path} "
                                  f"(nodes: {', '.join(by_name)})")
        try:
            params, remaps, _ = parse_assignments([f"{key}{sep}{value}"], where=f"override {arg!r}")
        except ParamError as exc:
            raise LaunchError(str(exc)) from None
        if target:
            by_name[target].params.update(params)
            by_name[target].remap.update(remaps)
            continue
        for n in spec.nodes:
            n.remap.update(remaps)
        for k, v in params.items():
            # a bare key:=v sets that parameter on every node whose launch entry has it
            having = [n for n in spec.nodes if k in n.params]
            if k == "links" and spec.links is not None:
                # the graph's links: every node that takes links and sets none follows, and every node that sets
                # its own too (a monitor kept links the graph no longer carried, "(no data)" for ever: a review)
                spec.links = v
                for n in having:
                    n.params[k] = v
                continue
            if k == "scenario":
                # the graph's world, whether or not the file names one (runtime.sharding.expand hands it to
                # the nodes that take one), and every node that sets its own follows too: `scenario:=FILE`
                # moves the whole graph (it was refused unless a node set it, so each needed NODE.scenario:=)
                if v is not None and (not isinstance(v, str) or not v):
                    raise LaunchError(f"override {arg!r}: scenario should be the path of a scenario file")
                spec.scenario = v
                for n in having:
                    n.params[k] = v
                continue
            if not having:
                raise LaunchError(f"override {arg!r}: no node in {spec.path} sets {k!r}; "
                                  f"use NODE.{k}:=value (nodes: {', '.join(by_name)})")
            for n in having:
                n.params[k] = v
    return spec


def resolve(spec: LaunchSpec, args: list[str]) -> LaunchSpec:
    """The spec as it runs: overrides applied, then the top-level links and `workers: N` expanded."""
    from .sharding import expand
    apply_overrides(spec, args)
    try:
        expand(spec)
    except SomError as exc:
        raise LaunchError(f"launch file {spec.path}: {exc}") from None
    return spec
