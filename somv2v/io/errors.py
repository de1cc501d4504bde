"""The one error of the importers and exporters: the message names the file, topic or field."""
from somv2v.errors import SomError


class LogFormatError(SomError):
    """A log that cannot be imported: unknown field layout, missing pose, absent topic, unreadable file."""


def need(module: str, fmt: str):
    """Import an optional library of the `io`/`view` extras, or stop with one line naming it."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise LogFormatError(f"{fmt} needs the python package {module.split('.')[0]!r} "
                             f"(pip install -e '.[io]'): {exc}") from None
