"""MCAP bags: the somv2v messages as they travel (msgpack bytes), readable by standard MCAP tools.

Channel: topic, message_encoding "msgpack", schema "somv2v/<Type>" (encoding "jsonschema",
the JSON Schema of the decoded map). Message: log_time = when it was written (recorder's
clock), publish_time = when it was published (header.pub_time_ns; for simulated bags, the
scan stamp), sequence = header.seq. Replay follows publish_time.
A writer is finished (summary + footer written) by close(); the recorder calls it on
Ctrl-C/SIGTERM, so an interrupted recording is a complete file.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import msgs
from msgs.jsonschema import json_schema_bytes, schema_name
from somv2v.errors import SomError

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class BagError(SomError):
    pass


class BagWriter:
    def __init__(self, path, compression: str = "zstd", chunk_size: int = 1 << 20):
        if compression not in _COMPRESSION:
            raise BagError(f"compression {compression!r}: use one of {', '.join(_COMPRESSION)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._w.start(profile="", library="somv2v")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.count = 0

    def write(self, topic: str, msg_type: str, payload: bytes, log_time_ns: int, publish_time_ns: int, seq: int = 0):
        ch = self._channels.get(topic)
        if ch is None:
            sid = self._schemas.get(msg_type)
            if sid is None:
                sid = self._w.register_schema(schema_name(msg_type), SCHEMA_ENCODING, json_schema_bytes(msg_type))
                self._schemas[msg_type] = sid
            ch = self._w.register_channel(topic, MESSAGE_ENCODING, sid, {"somv2v_type": msg_type})
            self._channels[topic] = ch
        self._w.add_message(ch, log_time_ns, bytes(payload), publish_time_ns, seq & 0xFFFFFFFF)
        self.count += 1

    def write_message(self, topic: str, msg, log_time_ns: int | None = None, publish_time_ns: int | None = None):
        stamp = msg.header.stamp_ns
        self.write(topic, type(msg).__name__, msgs.encode(msg), stamp if log_time_ns is None else log_time_ns,
                   stamp if publish_time_ns is None else publish_time_ns, msg.header.seq)

    def close(self):
        if self._f is not None:
            self._w.finish()
            self._f.close()
            self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class BagMessage:
    topic: str
    type: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int


def _open(path):
    p = Path(path)
    if not p.is_file():
        raise BagError(f"bag {path}: no such file")
    return p


def read_bag(path, topics=None):
    """Yield BagMessage in publish_time order (the order replay publishes them)."""
    p = _open(path)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            rows = []
            for schema, channel, message in reader.iter_messages(topics=list(topics) if topics else None):
                if channel.message_encoding != MESSAGE_ENCODING:
                    continue
                mtype = channel.metadata.get("somv2v_type") or (schema.name.split("/", 1)[-1] if schema else "")
                rows.append(BagMessage(channel.topic, mtype, message.data, message.log_time, message.publish_time))
    except (McapError, ValueError, OSError, EOFError) as exc:
        raise BagError(f"bag {path}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    rows.sort(key=lambda m: (m.publish_time_ns, m.topic))
    return rows


def bag_info(path) -> dict:
    p = _open(path)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise BagError(f"bag {path}: no summary section (an interrupted recording?)")
            st = summary.statistics
            topics = {}
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                topics[ch.topic] = {"type": sch.name if sch else "", "encoding": ch.message_encoding,
                                    "count": st.channel_message_counts.get(cid, 0)}
    except (McapError, ValueError, OSError, EOFError) as exc:
        raise BagError(f"bag {path}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    return {"path": str(p), "bytes": p.stat().st_size, "messages": st.message_count,
            "start_ns": st.message_start_time, "end_ns": st.message_end_time,
            "duration_s": (st.message_end_time - st.message_start_time) / 1e9 if st.message_count else 0.0,
            "topics": dict(sorted(topics.items()))}
