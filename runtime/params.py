"""ROS-style command-line arguments: `key:=value` is a parameter, `/from:=/to` a topic remap.

Values are parsed as YAML scalars/lists (`rate_hz:=10`, `links:=[Car1-Car2]`, `model:=null`).
`__name:=x` sets the node name.
"""
from __future__ import annotations

import re
import reprlib

import yaml

from somv2v.errors import SomError


class ParamError(SomError):
    pass


# `somv2v launch --check` runs each node's main with this set: the node reads and checks its parameters
# (and the files they name), then stops at params_checked() before it starts anything in the background or
# on the bus. A node that never calls it stops when it creates its Node (runtime.transport), so a check never
# starts a node for real.
CHECK_ENV = "SOMV2V_CHECK_PARAMS"


class ParamsChecked(BaseException):
    """Raised in check mode once a node's parameters have passed (runtime.runner returns 0 on it). A
    BaseException, as SystemExit is: a node's `except Exception` around its set-up must not take it for an error."""


def check_only() -> bool:
    import os
    return bool(os.environ.get(CHECK_ENV))


def params_checked() -> None:
    """A node's parameters are all read and checked: in check mode, stop here."""
    if check_only():
        raise ParamsChecked


def parse_assignments(args: list[str], where: str = "command line"):
    """-> (params, remaps, name or None)."""
    params, remaps, name = {}, {}, None
    for arg in args:
        key, sep, value = arg.partition(":=")
        if not sep or not key:
            raise ParamError(f"{where}: {arg!r} is not key:=value or /topic:=/other")
        if key == "__name":
            name = value
        elif key.startswith("/"):
            if not value.startswith("/"):
                raise ParamError(f"{where}: remap {arg!r}: the target must be a topic starting with '/'")
            remaps[key] = value
        else:
            try:
                params[key] = yaml.safe_load(value) if value != "" else ""
            except yaml.YAMLError as exc:
                # one line: the problem and its column, not PyYAML's several-line report (a probe, twentieth session)
                mark = getattr(exc, "problem_mark", None)
                at = f" at column {mark.column + 1}" if mark is not None else ""
                problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
                raise ParamError(f"{where}: value of {key!r} is not valid YAML{at}: {problem}") from None
    return params, remaps, name


def to_assignments(params: dict, remaps: dict, name: str | None = None) -> list[str]:
    """The inverse, for the launcher's child command lines (flow-style YAML keeps one arg per value)."""
    out = [f"__name:={name}"] if name else []
    for k, v in params.items():
        out.append(f"{k}:={yaml.safe_dump(v, default_flow_style=True, width=1 << 30).strip().removesuffix('...').strip()}")
    out += [f"{a}:={b}" for a, b in remaps.items()]
    return out


def get(params: dict, key: str, default, kind=None, node: str = "node", lo=None, hi=None, above=None):
    """A parameter with a type check that names the node and the key. A float is never NaN; ``lo`` / ``hi``
    bound it inclusively, ``above`` exclusively (a bound also refuses +-inf)."""
    value = params.get(key, default)
    if kind is float and isinstance(value, str) and _FLOAT_WORD.match(value.strip()):
        # YAML 1.1 reads 1e12, nan and inf as strings: "'1e12' should be float" hid the real complaint (a CLI
        # probe, 23rd session); as numbers they meet the checks below (NaN refused, the bounds)
        value = float(value)
    if kind is not None and value is not None and not isinstance(value, kind):
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        else:
            names = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise ParamError(f"{node}: parameter {key!r} = {short_repr(value)} should be {names}")
    if isinstance(value, float) and value != value:
        raise ParamError(f"{node}: parameter {key!r} is NaN; it should be a number")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if (lo is not None and not value >= lo) or (hi is not None and not value <= hi) or \
                (above is not None and not value > above):
            want = " and ".join(t for t in (f"> {above:g}" if above is not None else "",
                                           f">= {lo:g}" if lo is not None else "",
                                           f"<= {hi:g}" if hi is not None else "") if t)
            raise ParamError(f"{node}: parameter {key!r} = {value!r} should be {want}")
    return value


_FLOAT_WORD = re.compile(r"^[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|nan|inf|infinity)$", re.IGNORECASE)
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 2, 6, 6, 80, 80


def short_repr(value) -> str:
    """repr() bounded in depth and length: a YAML anchor reused ("billion laughs") made a parameter of 387M
    elements whose repr, for one error line, ran for minutes (a CLI probe, 23rd session)."""
    return _REPR.repr(value)


def apply_nice(params: dict, default: int, node: str) -> int:
    """The node's ``nice`` parameter (0..19, added to the process's priority; 0 = unchanged), applied.
    For nodes that serve the pipeline but are not on its critical path (simulator, displays)."""
    import os
    niceness = get(params, "nice", default, int, node)
    if not 0 <= niceness <= 19:
        raise ParamError(f"{node}: nice: {niceness} should be 0..19 (0 = the launcher's priority)")
    if niceness:
        os.nice(niceness)
    return niceness


def check_known(params: dict, known, node: str) -> None:
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ParamError(f"{node}: unknown parameter(s) {unknown}; known: {sorted(known)}")
