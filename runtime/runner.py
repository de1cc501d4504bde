"""Run one node in this process: `python -m runtime.runner TYPE key:=value ... /a:=/b`.

Sets up logging, turns SIGINT/SIGTERM into a clean stop, asks Linux to SIGTERM this
process if the launcher dies (so no node outlives a killed launcher), and turns a
SomError into one line on stderr with exit code 2.

SOMV2V_PROFILE=DIR runs the node's main thread under cProfile, timed by that thread's CPU time (so
waits in poll and on the GIL do not count), and writes DIR/<node name>.prof when it stops (read it
with `python -m pstats`). The launcher passes the environment on, so
`SOMV2V_PROFILE=/tmp/prof somv2v launch FILE` profiles every node of a graph.
"""
from __future__ import annotations

import importlib
import logging
import os
import signal
import sys

from somv2v.errors import SomError
from somv2v.process import die_with_parent

from .config import ConfigError
from .params import ParamError, ParamsChecked, parse_assignments
from .registry import NODE_TYPES


def load_node(node_type: str):
    target = NODE_TYPES.get(node_type)
    if target is None:
        raise ParamError(f"unknown node type {node_type!r}; known: {', '.join(sorted(NODE_TYPES))}")
    module, _, func = target.partition(":")
    try:
        return getattr(importlib.import_module(module), func)
    except ImportError as exc:
        raise ParamError(f"node {node_type!r} cannot start: {exc}") from None


def run(node_type: str, params: dict, remaps: dict, name: str | None = None) -> int:
    name = name or node_type
    level = os.environ.get("SOMV2V_LOG_LEVEL", "INFO").strip().upper()
    if level not in ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"):
        # LOUD was taken without a word (a CLI probe, 23rd session)
        raise ConfigError(f"SOMV2V_LOG_LEVEL={os.environ['SOMV2V_LOG_LEVEL']!r}: expected DEBUG, INFO, WARNING, "
                          f"ERROR or CRITICAL")
    logging.basicConfig(level=level, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    stop = {"flag": False}

    def on_signal(signum, _frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    main = load_node(node_type)
    prof_dir = os.environ.get("SOMV2V_PROFILE")
    if not prof_dir:
        main(params, remaps, name, lambda: stop["flag"])
        return 0
    import cProfile
    from pathlib import Path
    import time
    prof = cProfile.Profile(time.thread_time)
    try:
        prof.runcall(main, params, remaps, name, lambda: stop["flag"])
    finally:  # also when the node fails: the profile says where it was
        Path(prof_dir).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(Path(prof_dir) / f"{name.strip('/').replace('/', '_') or node_type}.prof"))
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if os.environ.get("SOMV2V_LAUNCHED"):
        die_with_parent()
    if not argv:
        print("usage: python -m runtime.runner NODE_TYPE [key:=value ...] [/topic:=/other ...]", file=sys.stderr)
        return 2
    who = argv[0]   # the node's name once it is known (a launched node's __name), else its type
    try:
        params, remaps, name = parse_assignments(argv[1:])
        who = name or who
        return run(argv[0], params, remaps, name)
    except SomError as exc:
        msg = str(exc)   # nodes name themselves in their errors ("scar: ..."): no second "scar: " in front
        print(msg if msg.startswith((f"{who}: ", f"{argv[0]}: ")) else f"{who}: {msg}", file=sys.stderr)
        return 2
    except (OSError, UnicodeDecodeError) as exc:   # a file the node was given (output path, input file)
        from runtime.cli import os_error_line
        print(f"{who}: {os_error_line(exc)}", file=sys.stderr)
        # 1, not 2: the launcher stops the whole launch on 2 (a configuration error) but respawns a node
        # that exits 1, and an OSError may be passing (a full disk, a file being replaced)
        return 1
    except ParamsChecked:   # launch --check: the node's parameters passed (runtime.params.CHECK_ENV)
        return 0
    except KeyboardInterrupt:
        return 0


def _exit_now(rc: int) -> None:
    """End a node process without the interpreter's teardown. The node's work is done by then (its files
    closed, its sockets closed, its profile written), but unloading numba/llvmlite, numpy and ONNX Runtime took
    0.5-0.9 s more, and on a loaded machine the launcher's stop grace ran out and it SIGKILLed scar and the
    channel workers on every Ctrl-C (a README probe, 22nd session)."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


if __name__ == "__main__":
    _exit_now(main() or 0)
