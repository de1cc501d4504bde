"""ZeroMQ CURVE for the bus (optional): encryption and a key allow-list, with pyzmq's own zmq.auth.

Off unless SOMV2V_CURVE_KEYS names a key directory (`somv2v keys generate DIR NAME ...`):
- every `DIR/*.key` (public) is an allowed peer; a peer without CURVE, or with a key not
  in the directory, fails the handshake and never gets a byte;
- this process uses `DIR/$SOMV2V_CURVE_NAME.key_secret` (default name: `node`); the master
  uses `DIR/master.key_secret`, and everyone finds it through `DIR/master.key`;
- servers (the master's ROUTER, every publisher's XPUB) run a ZAP authenticator thread;
  clients (heartbeat DEALER, SUB) learn each publisher's public key from the master,
  which relays the `key` the publisher put in its heartbeat.
Binding stays loopback-only unless SOMV2V_BIND_HOST says otherwise.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth

from .config import ConfigError

MASTER_NAME = "master"


@dataclass(frozen=True)
class Keys:
    directory: Path
    name: str
    public: bytes   # z85
    secret: bytes   # z85
    master: bytes   # z85 public key of the master


def key_dir() -> Path | None:
    raw = os.environ.get("SOMV2V_CURVE_KEYS")
    return Path(raw) if raw else None


def _load_pair(directory: Path, name: str) -> tuple[bytes, bytes]:
    path = directory / f"{name}.key_secret"
    if not path.is_file():
        raise ConfigError(f"SOMV2V_CURVE_KEYS={directory}: no {path.name} (make one with "
                          f"`somv2v keys generate {directory} {name}`)")
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (ValueError, OSError) as exc:
        raise ConfigError(f"{path}: not a ZeroMQ certificate ({exc})") from None
    if secret is None:
        raise ConfigError(f"{path}: has no secret key")
    return public, secret


def load(name: str | None = None) -> Keys | None:
    """This process's keys, or None when CURVE is off. A missing or broken key file is a ConfigError."""
    directory = key_dir()
    if directory is None:
        return None
    if not directory.is_dir():
        raise ConfigError(f"SOMV2V_CURVE_KEYS={directory}: no such directory")
    if not zmq.has("curve"):
        raise ConfigError("SOMV2V_CURVE_KEYS is set but this libzmq has no CURVE support")
    name = name or os.environ.get("SOMV2V_CURVE_NAME", "node")
    public, secret = _load_pair(directory, name)
    master_file = directory / f"{MASTER_NAME}.key"
    if not master_file.is_file():
        raise ConfigError(f"SOMV2V_CURVE_KEYS={directory}: no {master_file.name} (the master's public key)")
    try:
        master, _ = zmq.auth.load_certificate(master_file)
    except (ValueError, OSError) as exc:   # a traceback in every command (an ops review)
        raise ConfigError(f"{master_file}: not a ZeroMQ certificate ({exc})") from None
    return Keys(directory, name, public, secret, master)


def master_public(keys: Keys | None) -> bytes | None:
    return keys.master if keys else None


def start_authenticator(ctx: zmq.Context, keys: Keys | None):
    """A ZAP handler on ctx that admits only the public keys in the key directory; None when CURVE is off."""
    if keys is None:
        return None
    from zmq.auth.thread import ThreadAuthenticator
    # pyzmq's configure_curve swallows a key it cannot load and then admits no one, the listed keys included,
    # while the master said it ran (an ops review): every public key is read here first, a bad one is one line
    for f in sorted(Path(keys.directory).glob("*.key")):
        try:
            zmq.auth.load_certificate(f)
        except (ValueError, OSError) as exc:
            raise ConfigError(f"{f}: not a ZeroMQ certificate ({exc}); the key directory admits the public keys "
                              "in it, so remove or mend this one") from None
    auth = ThreadAuthenticator(ctx)
    auth.start()
    auth.configure_curve(domain="*", location=str(keys.directory))
    return auth


def server(sock, keys: Keys | None) -> None:
    """Make a binding socket a CURVE server (before bind)."""
    if keys is None:
        return
    sock.curve_secretkey = keys.secret
    sock.curve_publickey = keys.public
    sock.curve_server = True


def client(sock, keys: Keys | None, server_key) -> None:
    """Set the CURVE client keys for the next connect() (libzmq copies options per connection)."""
    if keys is None:
        return
    if not server_key:
        raise ValueError("the peer sent no CURVE public key")
    sock.curve_secretkey = keys.secret
    sock.curve_publickey = keys.public
    sock.curve_serverkey = server_key.encode() if isinstance(server_key, str) else server_key


def generate(directory, names) -> list[Path]:
    """Write NAME.key and NAME.key_secret for each name (a `master` pair too, if the directory has none)."""
    directory = Path(directory)
    names = list(names)
    for name in names:  # every name checked before anything is written (a refused one left an empty directory)
        if not name or "/" in name or name.startswith("."):
            raise ConfigError(f"key name {name!r}: use a plain word")
    # a master pair only where there is no master key at all: on a host given the master's public key (the
    # documented setup), a new pair replaced it and every handshake with the real master failed (an ops review)
    if not any((directory / f"{MASTER_NAME}{ext}").exists() for ext in (".key", ".key_secret")) \
            and MASTER_NAME not in names:
        names.insert(0, MASTER_NAME)
    for name in names:   # all refused before any is written (hostC's pair was written, then hostA refused)
        for ext in (".key_secret", ".key"):
            if (directory / f"{name}{ext}").exists():
                raise ConfigError(f"{directory / name}{ext} exists; not overwriting it")
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for name in names:
        public, secret = zmq.auth.create_certificates(directory, name)
        os.chmod(secret, 0o600)
        out += [Path(public), Path(secret)]
    return out
