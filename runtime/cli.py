"""The `somv2v` command: a small argparse dispatcher.

Each command group lives in its own module and registers its own sub-parser.
Modules are imported lazily, only for the command that runs, so `somv2v topic`
never imports torch or sionna. A group whose module is missing (not written yet,
or an optional extra not installed) is still listed in `somv2v --help`; running it
prints "this command needs ..." instead of a traceback.

To add a command group: append (name, "package.module:register", help, needs) to
COMMANDS. `register(subparsers, name)` (or `register(subparsers)`) must add a parser called
`name` and set `func=callable(args) -> int | None` on it via `set_defaults`; a
one-argument register may add all of its module's commands at once.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import sys

# (command name, "module:register function", one-line help, what it needs if the module is absent)
COMMANDS: list[tuple[str, str, str, str]] = [
    ("launch", "runtime.cli_launch:register", "start the nodes of a YAML launch file", "the somv2v runtime (pip install -e .)"),
    ("run", "runtime.cli_run:register", "run one node in the foreground", "the somv2v runtime (pip install -e .)"),
    ("topic", "runtime.cli_topic:register", "list / info / echo / hz of live topics", "the somv2v runtime (pip install -e .)"),
    ("node", "runtime.cli_node:register", "list / info of live nodes", "the somv2v runtime (pip install -e .)"),
    ("bag", "runtime.cli_bag:register", "record / play / info / recover / sim / import / export of MCAP bags", "the somv2v runtime (pip install -e .)"),
    ("keys", "runtime.cli_keys:register", "CURVE keys for an authenticated bus across hosts", "the somv2v runtime (pip install -e .)"),
    ("bench", "runtime.cli_bench:register", "latency benchmark of the pipeline (1, 6, 18, 72 links)", "the somv2v runtime (pip install -e .)"),
    ("scenario", "somv2v.world.cli_scenario:register", "generate / show / validate scenario files", "the world package (somv2v.world)"),
    ("dataset", "somv2v.world.cli:register", "build / info / show of training datasets", "the world package (somv2v.world.cli) and the `rt` extra"),
    ("train", "somv2v.scar.cli:register", "train the ScaR SegNet", "the ScaR package (somv2v.scar.cli) and the `train` extra"),
    ("evaluate", "somv2v.scar.cli:register", "evaluate a ScaR model", "the ScaR package (somv2v.scar.cli) and the `train` extra"),
    ("export", "somv2v.scar.cli:register", "export a ScaR model to ONNX", "the ScaR package (somv2v.scar.cli) and the `train` extra"),
    ("channel", "somv2v.channel.cli:register", "fit / validate the channel model", "the channel package (somv2v.channel.cli)"),
]


def _load_register(target: str):
    """Import `module:function`; return (function, None) or (None, reason)."""
    module_name, _, func_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        return None, f"module {exc.name!r} is not available"
    except ImportError as exc:  # an extra (torch, sionna) is missing deeper down
        return None, str(exc)
    func = getattr(module, func_name, None)
    if func is None:
        return None, f"{module_name} has no function {func_name!r}"
    return func, None


def _unavailable(name: str, needs: str, reason: str):
    def run(_args) -> int:
        print(f"somv2v {name}: this command needs {needs} ({reason})", file=sys.stderr)
        return 2
    return run


def _call_register(func, sub, name: str) -> None:
    """Call `register(subparsers, name)` or `register(subparsers)`, whichever the module wrote.

    A one-argument register may add several commands at once (train, evaluate, export)."""
    try:
        n_params = len(inspect.signature(func).parameters)
    except (TypeError, ValueError):
        n_params = 2
    if n_params >= 2:
        func(sub, name)
    else:
        func(sub)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Without `only`: the help view, nothing imported. With `only`: import just that command's module."""
    parser = argparse.ArgumentParser(prog="somv2v", description="LiDAR-driven real-time V2V channel model")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, target, help_text, needs in COMMANDS:
        if only is None:
            sub.add_parser(name, help=help_text, add_help=False).set_defaults(func=None)
            continue
        if name != only:
            continue
        func, reason = _load_register(target)
        if func is None:
            p = sub.add_parser(name, help=help_text)
            p.add_argument("rest", nargs=argparse.REMAINDER)
            p.set_defaults(func=_unavailable(name, needs, reason))
        else:
            _call_register(func, sub, name)
        break
    return parser


def os_error_line(exc: BaseException) -> str:
    """One line for an OSError / UnicodeDecodeError: what went wrong and with which path."""
    if isinstance(exc, OSError) and exc.strerror:
        names = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
        return f"{' -> '.join(names)}: {exc.strerror}" if names else exc.strerror
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    from somv2v.errors import SomError

    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    known = {c[0] for c in COMMANDS}
    parser = build_parser(command if command in known else None)
    args, rest = parser.parse_known_args(argv)
    if rest and isinstance(getattr(args, "overrides", None), list) and all(":=" in a for a in rest):
        # `launch FILE --check NODE.key:=value`: the positional overrides were already taken (empty) when
        # argparse met --check, so the ones after it came back unparsed (a README probe, 21st session)
        args.overrides += rest
    elif rest:
        parser.parse_args(argv)   # argparse's own error for what is left (exit 2)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0 if command is None else 2
    if getattr(args, "sigterm_interrupts", False):
        # the commands that write an output beside it and rename it when whole: SIGTERM (`timeout`, `kill`, a CI
        # job's stop) stops them as Ctrl-C does, so that their temporary file goes too (it stayed: a bag review)
        import signal

        def interrupt(signum, frame):
            raise KeyboardInterrupt
        signal.signal(signal.SIGTERM, interrupt)
    try:
        rc = func(args)
    except SomError as exc:
        print(f"somv2v {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `somv2v topic list | head` (an OSError: before the clause below)
        sys.stderr.close()
        return 0
    except (OSError, UnicodeDecodeError) as exc:
        # a path the command could not read or write (a directory, no permission, a full disk, not text):
        # the user's file, so one line that names it, not a traceback
        print(f"somv2v {args.command}: {os_error_line(exc)}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
