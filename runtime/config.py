"""Runtime settings from the environment (like ROS_MASTER_URI), with loopback defaults."""
from __future__ import annotations

import os
import re

from somv2v.errors import SomError

DEFAULT_MASTER_URI = "tcp://127.0.0.1:11511"
DEFAULT_MAX_MESSAGE_BYTES = 64 * 1024 * 1024  # a 24k-point scan is ~0.3 MB; 64 MiB leaves room for dense clouds


class ConfigError(SomError):
    pass


def master_uri(uri: str | None = None) -> str:
    """SOMV2V_MASTER_URI (or ``uri``, given in code): the one well-known endpoint every node and tool talks to."""
    given = uri is not None
    uri = uri if given else os.environ.get("SOMV2V_MASTER_URI", DEFAULT_MASTER_URI)
    what = "master_uri" if given else "SOMV2V_MASTER_URI"
    if not isinstance(uri, str) or not uri.startswith(("tcp://", "ipc://")):
        raise ConfigError(f"{what}={uri!r}: expected tcp://HOST:PORT or ipc://PATH")
    if uri.startswith("tcp://"):
        # tcp://nohost was a ZMQError traceback in every tool, and port 99999 bound 34463 (mod 65536) while
        # the clients looked at 99999 (a fault probe, 22nd session)
        host, sep, port = uri[6:].rpartition(":")
        if not sep or not host or not (port.isascii() and port.isdecimal()) or not 1 <= int(port) <= 65535:
            raise ConfigError(f"{what}={uri!r}: expected tcp://HOST:PORT with a port from 1 to 65535")
    elif len(uri) <= 6:
        raise ConfigError(f"{what}={uri!r}: expected ipc://PATH")
    return uri


def bind_host() -> str:
    """SOMV2V_BIND_HOST: interface publishers bind to. Loopback by default; 0.0.0.0 (or an IP) for other hosts."""
    host = os.environ.get("SOMV2V_BIND_HOST", "127.0.0.1")
    if not host or any(c in host for c in " /:") and not host.startswith("["):
        raise ConfigError(f"SOMV2V_BIND_HOST={host!r}: expected an interface address (127.0.0.1, 0.0.0.0, an IP "
                          f"of this host, or an interface name)")
    return host


# a host name or IPv4 address, or an [IPv6] address (with a %zone): what an endpoint tcp://HOST:PORT may name (the
# master refuses a heartbeat whose endpoint does not match: runtime.master._endpoint_ok)
HOST_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._\-]*|\[[0-9A-Za-z:.%]+\]")


def advertise_host() -> str:
    """SOMV2V_ADVERTISE_HOST: the address other hosts use to reach this one (defaults to the bind host)."""
    host = os.environ.get("SOMV2V_ADVERTISE_HOST")
    if host:
        # "bad host" registered, and only the subscribers said "cannot connect to tcp://bad host:PORT" (a CLI
        # probe, 23rd session): a host name or an address, no spaces, slashes or scheme
        if not HOST_RE.fullmatch(host):
            raise ConfigError(f"SOMV2V_ADVERTISE_HOST={host!r}: expected this host's name or address as others see "
                              f"it (a host name, an IPv4 address, or [IPv6])")
        return host
    bind = bind_host()
    if bind in ("0.0.0.0", "*"):
        raise ConfigError("SOMV2V_BIND_HOST=0.0.0.0 needs SOMV2V_ADVERTISE_HOST (this host's address as others see it)")
    return bind


def max_message_bytes() -> int:
    """SOMV2V_MAX_MESSAGE_BYTES: larger messages are refused by publishers and cut off by subscribers."""
    raw = os.environ.get("SOMV2V_MAX_MESSAGE_BYTES")
    if raw is None:
        return DEFAULT_MAX_MESSAGE_BYTES
    try:
        value = int(raw)
        assert value > 0
    except (ValueError, AssertionError):
        raise ConfigError(f"SOMV2V_MAX_MESSAGE_BYTES={raw!r}: expected a positive integer") from None
    return value
