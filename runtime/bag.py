"""MCAP bags: the somv2v messages as they travel (msgpack bytes), readable by standard MCAP tools.

Channel: topic, message_encoding "msgpack", schema "somv2v/<Type>" (encoding "jsonschema",
the JSON Schema of the decoded map). Message: log_time = when it was written (recorder's
clock), publish_time = when it was published (header.pub_time_ns; for simulated bags, the
scan stamp), sequence = header.seq. Replay follows publish_time.
A writer is finished (summary + footer written) by close(); the recorder calls it on
Ctrl-C/SIGTERM, so an interrupted recording is a complete file. A recording killed with
SIGKILL (or a power cut) has no summary: `recover_bag` (`somv2v bag recover`) reads its
records one by one and writes every complete message into a finished file. The recorder
flushes the open chunk every second, so at most about a second of messages is lost.
Reading streams the file chunk by chunk (`iter_bag`): memory stays bounded by a chunk and
the reorder window, not by the bag.
"""
from __future__ import annotations

import heapq
import itertools
import errno
import logging
import os
import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError

# what reading a damaged or foreign file raises: mcap's read_magic gives a struct.error on a file shorter than
# its 8-byte magic, which was a traceback in `bag info` / `bag play` (a bag review)
READ_ERRORS = (McapError, ValueError, OSError, EOFError, struct.error)
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import msgs
from msgs.jsonschema import json_schema_bytes, schema_name
from somv2v.errors import SomError

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
U64 = 1 << 64
REORDER_NS = 500_000_000   # replay order is publish_time; a bag is stored in log_time order, which differs by
                           # the recording latency (milliseconds): half a second of look-ahead sorts it
HOLD_MAX_NS = 10_000_000_000   # the longest a message waits in iter_bag's reorder (log time): 10 s
log = logging.getLogger("bag")


class BagError(SomError):
    pass


def check_compression(compression: str) -> None:
    """BagError unless ``compression`` is one BagWriter writes (also for a caller that checks before it opens one)."""
    if compression not in _COMPRESSION:
        raise BagError(f"compression {compression!r}: use one of {', '.join(_COMPRESSION)}")


class _Stream:
    """The file under a BagWriter: what mcap's Writer calls (write, tell, flush, close), readable too, so that its
    bytes can be copied to a new file if the path stops naming it (see BagWriter.keep_linked)."""

    def __init__(self, path: Path):
        self.f = open(path, "w+b")

    def write(self, b):
        return self.f.write(b)

    def tell(self):
        return self.f.tell()

    def flush(self):
        self.f.flush()

    def close(self):
        self.f.close()

    def identity(self):
        st = os.fstat(self.f.fileno())
        return st.st_dev, st.st_ino

    def move_to(self, path: Path) -> None:
        """Copy every byte written so far into a new file at ``path`` and go on writing there (same offsets, so
        the MCAP indexes written later stay right)."""
        self.f.flush()
        end, fd = self.f.tell(), self.f.fileno()
        # into a temporary name beside it, renamed once whole: a copy that fails (a full disk) leaves nothing
        # half-written at ``path`` and the bag goes on in its old file (review, 22nd session)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
        new = open(tmp, "w+b")
        try:
            off = 0
            while off < end:
                chunk = os.pread(fd, min(1 << 22, end - off), off)
                if not chunk:
                    raise OSError(errno.EIO, f"could not read the bag's bytes back at {off} of {end}", str(path))
                new.write(chunk)
                off += len(chunk)
            new.flush()
            os.replace(tmp, path)
        except BaseException:
            new.close()
            tmp.unlink(missing_ok=True)
            raise
        self.f.close()
        self.f = new


class BagWriter:
    def __init__(self, path, compression: str = "zstd", chunk_size: int = 1 << 20):
        check_compression(compression)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = _Stream(self.path)
        self._ident = self._f.identity()   # (device, inode) of the file being written: gone() compares the path's
        self._w = Writer(self._f, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._w.start(profile="", library="somv2v")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.count = 0

    def write(self, topic: str, msg_type: str, payload: bytes, log_time_ns: int, publish_time_ns: int, seq: int = 0):
        """Add one message. Raises BagError, before anything is written, for a time MCAP cannot store
        (MCAP times are unsigned 64-bit): the file stays valid and the caller may go on."""
        for name, t in (("log_time", log_time_ns), ("publish_time", publish_time_ns)):
            if not isinstance(t, int) or not 0 <= t < U64:
                raise BagError(f"{topic}: {name} {t!r} is not an unsigned 64-bit time in ns")
        # one channel per topic and type: a message of a second type on a topic went into the first type's
        # channel, under the wrong schema
        ch = self._channels.get((topic, msg_type))
        if ch is None:
            sid = self._schemas.get(msg_type)
            if sid is None:
                sid = self._w.register_schema(schema_name(msg_type), SCHEMA_ENCODING, json_schema_bytes(msg_type))
                self._schemas[msg_type] = sid
            ch = self._w.register_channel(topic, MESSAGE_ENCODING, sid, {"somv2v_type": msg_type})
            self._channels[(topic, msg_type)] = ch
        self._w.add_message(ch, log_time_ns, bytes(payload), publish_time_ns, seq & 0xFFFFFFFF)
        self.count += 1

    def write_message(self, topic: str, msg, log_time_ns: int | None = None, publish_time_ns: int | None = None):
        stamp = msg.header.stamp_ns
        self.write(topic, type(msg).__name__, msgs.encode(msg), stamp if log_time_ns is None else log_time_ns,
                   stamp if publish_time_ns is None else publish_time_ns, msg.header.seq)

    def flush(self) -> None:
        """End the open chunk and write it out, so a killed recorder loses only what came after."""
        if self._f is not None:
            end_chunk = getattr(self._w, "_Writer__finalize_chunk", None)  # mcap 1.x has no public call for it
            if end_chunk is not None:
                end_chunk()
            self._f.flush()  # to the OS: a SIGKILL of this process no longer loses it

    def gone(self) -> bool:
        """True when the path no longer names the file being written (removed, or replaced by another)."""
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return True
        return (st.st_dev, st.st_ino) != self._ident

    def keep_linked(self, fallback=None) -> Path | None:
        """If the bag's file was removed (or its folder) while being written, write every byte so far back under
        its path, or ``fallback(path)`` where another file took the path, and go on there. Returns the new path,
        or None when nothing was wrong. A recording whose file was removed went on into the unlinked file and
        ended with "wrote N messages", leaving nothing (a fault probe, 22nd session); ros2 bag record does so too."""
        if self._f is None or not self.gone():
            return None
        to = self.path
        if to.exists():
            to = Path(fallback(to)) if fallback else to.with_name(to.stem + ".rescued" + to.suffix)
        to.parent.mkdir(parents=True, exist_ok=True)
        self._f.move_to(to)
        self.path, self._ident = to, self._f.identity()
        return to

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
        # a folder said "no such file" (a review, 30th session)
        raise BagError(f"bag {path}: " + ("a folder, not a bag file" if p.is_dir() else
                                          "not a regular file" if p.exists() else "no such file"))
    return p


RECOVER_HINT = "`somv2v bag recover {path}` gets its complete messages back"


def _unreadable(path, exc) -> BagError:
    return BagError(f"bag {path}: not a readable MCAP file ({type(exc).__name__}: {exc}); an interrupted "
                    f"recording? " + RECOVER_HINT.format(path=path))


def _summary(reader, path):
    try:
        summary = reader.get_summary()
    except (*READ_ERRORS, KeyError) as exc:
        raise _unreadable(path, exc) from None
    if summary is None or summary.statistics is None:
        raise BagError(f"bag {path}: no summary section (an interrupted recording?); " + RECOVER_HINT.format(path=path))
    return summary


def iter_bag(path, topics=None, start_offset_ns: int = 0, reorder_ns: int = REORDER_NS):
    """Yield the BagMessages in publish_time order, streaming chunk by chunk (bounded memory).
    start_offset_ns: skip what was published less than this after the bag's first message."""
    p = _open(path)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            summary = _summary(reader, path)
            t_begin = summary.statistics.message_start_time
            t_first = None
            if start_offset_ns:
                # `start` counts from the first publish_time: read the first half second (its first chunks) for it
                t_first = min((m.publish_time for _, ch, m in reader.iter_messages(
                    topics=list(topics) if topics else None, log_time_order=True,
                    ending_before=t_begin + reorder_ns) if ch.message_encoding == MESSAGE_ENCODING), default=t_begin)
            starting_at = max(0, t_begin + start_offset_ns - reorder_ns) if start_offset_ns else None
            heap, order = [], itertools.count()
            for schema, channel, message in reader.iter_messages(topics=list(topics) if topics else None,
                                                                 log_time_order=True, starting_at=starting_at):
                if channel.message_encoding != MESSAGE_ENCODING:
                    continue
                mtype = channel.metadata.get("somv2v_type") or (schema.name.split("/", 1)[-1] if schema else "")
                heapq.heappush(heap, (message.publish_time, channel.topic, next(order),
                                      BagMessage(channel.topic, mtype, message.data, message.log_time,
                                                 message.publish_time)))
                # out when no later message can be published before it (publish times trail log times by at most
                # the window), or when it has been held HOLD_MAX_NS of log time: a publisher whose clock stepped an
                # hour ahead held every later message here, the whole bag in memory (a bag review). Releasing after
                # the window alone broke the order of a recording whose hosts' clocks differ by 2 s (a re-review):
                # clocks apart by less than HOLD_MAX_NS keep the order, memory holds at most that much of the bag
                while heap and (heap[0][0] < message.log_time - reorder_ns
                                or heap[0][3].log_time_ns < message.log_time - HOLD_MAX_NS):
                    m = heapq.heappop(heap)[3]
                    if t_first is None:
                        t_first = m.publish_time_ns
                    if m.publish_time_ns >= t_first + start_offset_ns:
                        yield m
            while heap:
                m = heapq.heappop(heap)[3]
                if t_first is None:
                    t_first = m.publish_time_ns
                if m.publish_time_ns >= t_first + start_offset_ns:
                    yield m
    except READ_ERRORS as exc:
        raise _unreadable(path, exc) from None


def read_bag(path, topics=None):
    """All BagMessages in publish_time order (a list: for tests and small bags; replay uses iter_bag)."""
    rows = list(iter_bag(path, topics))
    rows.sort(key=lambda m: (m.publish_time_ns, m.topic))
    return rows


def bag_topics(path, topics=None) -> dict:
    """topic -> somv2v message type of a finished bag's msgpack channels (from its summary, no data read)."""
    p = _open(path)
    try:
        with open(p, "rb") as f:
            summary = _summary(make_reader(f), path)
    except READ_ERRORS as exc:
        raise _unreadable(path, exc) from None
    out, most = {}, {}
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    for cid, ch in summary.channels.items():
        if ch.message_encoding != MESSAGE_ENCODING or (topics and ch.topic not in topics):
            continue
        sch = summary.schemas.get(ch.schema_id)
        n = counts.get(cid, 0)
        if ch.topic not in most or n > most[ch.topic]:   # of a topic with a channel per type, the type of most of it
            most[ch.topic] = n
            out[ch.topic] = ch.metadata.get("somv2v_type") or (sch.name.split("/", 1)[-1] if sch else "")
    return out


def check_output_file(out, flag: str = "output") -> Path:
    """``out`` as a Path, refused (BagError) when it could not be written: something other than a regular file is
    there (a command that writes beside and renames over would replace a device node, a FIFO or a socket; as root,
    `-o /dev/null` broke /dev/null for the machine: review, eighteenth session), or its folder cannot be made or
    written. The rule is every output's (somv2v.outputs)."""
    from somv2v.outputs import check_output_file as check
    try:
        return check(out, flag, example=".mcap")
    except SomError as exc:
        raise BagError(str(exc)) from None


def refuse_same_file(out, src, command: str) -> None:
    """BagError when ``out`` is the bag ``src`` that ``command`` reads (writing it would replace its input)."""
    if Path(out).resolve() == Path(src).resolve():
        raise BagError(f"{command}: the output {out} must not be the input")


def finish_output(tmp, out) -> None:
    """Move a finished temporary file over ``out`` with the permissions a new file gets (mkstemp's are 0600)."""
    import os
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, out)


def recover_bag(src, dst, compression: str = "zstd") -> dict:
    """Copy every complete message of a damaged bag (a killed recording: no summary, a cut-off chunk; flipped
    bits) into a finished one. Reads the records in order: a chunk whose CRC or compression is broken is
    skipped and the next record read (its length still says where that is); the walk stops at a record that
    is cut off or whose length runs past the file. (Review, eighteenth session: the walk stopped at the
    first bad chunk, so a bag with a few flipped bits gave back nothing of what followed them, while
    `bag info` and `bag play` read it all.)"""
    import io

    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.exceptions import UnsupportedCompressionError
    from mcap.stream_reader import breakup_chunk, read_magic
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    p = _open(src)
    refuse_same_file(dst, p, "bag recover")
    schemas, channels, n, stopped, bad_chunks = {}, {}, 0, "end of file", 0
    size = p.stat().st_size
    parsers = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read}

    def records(stream, count_bad=True):
        nonlocal bad_chunks
        read_magic(stream)
        while True:
            opcode = stream.read1()
            length = stream.read8()
            if length > size:
                raise BagError(f"a record of {length} bytes in a file of {size}")
            body = stream.read(length)
            if len(body) < length:
                raise EOFError("cut off")
            if opcode == Opcode.FOOTER:
                return
            if opcode == Opcode.CHUNK:
                try:
                    got = breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(body))), validate_crc=True)
                except UnsupportedCompressionError:   # not damage: this machine lacks the codec
                    raise
                except Exception:   # a broken CRC, compression or inner record: this chunk only
                    bad_chunks += count_bad
                    continue
                yield from got
            elif opcode == Opcode.MESSAGE:
                yield Message.read(ReadDataStream(io.BytesIO(body)), length)
            elif opcode in parsers:
                yield parsers[opcode](ReadDataStream(io.BytesIO(body)))

    # first the schemas and channels of the whole file: the writer puts each once, in the chunk open when it
    # was registered (or in the summary of a finished file), so a damaged chunk must not take with it every
    # later message of a channel it happened to define
    with open(p, "rb") as f:
        try:
            for rec in records(ReadDataStream(f), count_bad=False):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
        except UnsupportedCompressionError as exc:
            raise BagError(f"bag {src}: {exc}") from None
        except Exception:   # cut off: what came before it is known
            pass
    class _WriteFailed(Exception):
        pass

    # into a temporary file beside the output, moved there only when whole: a Ctrl-C finished the partial bag
    # under the output's name (BagWriter's exit), a readable bag of a part of the messages, said nowhere (a bag
    # review); `bag sim` and `bag export` already wrote so
    import tempfile
    try:
        Path(dst).parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{Path(dst).name}.", suffix=".partial", dir=Path(dst).parent)
        os.close(fd)
    except OSError as exc:
        raise BagError(f"bag recover: cannot write {dst}: {exc.strerror or exc}; nothing was written (give "
                       "another place with -o)") from None
    try:
        try:
            with open(p, "rb") as f, BagWriter(tmp, compression) as w:
                try:
                    for rec in records(ReadDataStream(f)):
                        if isinstance(rec, Message):
                            ch = channels.get(rec.channel_id)
                            if ch is None or ch.message_encoding != MESSAGE_ENCODING:
                                continue
                            sch = schemas.get(ch.schema_id)
                            mtype = ch.metadata.get("somv2v_type") or (sch.name.split("/", 1)[-1] if sch else "")
                            if mtype not in msgs.types.MESSAGE_TYPES:
                                continue
                            try:
                                w.write(ch.topic, mtype, rec.data, rec.log_time, rec.publish_time, rec.sequence)
                            except OSError as exc:   # the output side (a full disk): not damage in the input
                                raise _WriteFailed(exc) from None
                            n += 1
                except _WriteFailed:
                    raise
                except Exception as exc:  # whatever a cut-off or corrupt record raises, what came before it is kept
                    # "EndOfFile: " read as unfinished (a README probe): a record cut off by the kill, said so
                    stopped = ("a record cut off at the end (the recording was killed)"
                               if type(exc).__name__ == "EndOfFile" else f"{type(exc).__name__}: {exc}")
        except (_WriteFailed, OSError) as exc:
            # review, nineteenth session: on a full disk (the default output sits beside the bag) this ended in
            # "No space left on device" naming no file, and left an empty output behind
            err = exc.args[0] if isinstance(exc, _WriteFailed) else exc
            raise BagError(f"bag recover: cannot write {dst}: {getattr(err, 'strerror', None) or err}; nothing was "
                           "written (give another place with -o)") from None
        if n == 0:
            raise BagError(f"bag {src}: no complete somv2v message could be recovered ({stopped}"
                           f"{f'; {bad_chunks} damaged chunk(s) skipped' if bad_chunks else ''})")
        finish_output(tmp, dst)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return {"messages": n, "topics": sorted({c.topic for c in channels.values()}), "stopped": stopped,
            "bad_chunks": bad_chunks, "output": str(dst)}


def bag_info(path) -> dict:
    p = _open(path)
    try:
        with open(p, "rb") as f:
            summary = _summary(make_reader(f), path)
            st = summary.statistics
            topics = {}
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                n = st.channel_message_counts.get(cid, 0)
                row = topics.setdefault(ch.topic, {"type": "", "encoding": ch.message_encoding, "count": 0,
                                                   "types": {}})
                # a topic may have a channel per type (a recorder beside a publisher of another type): each
                # counted, where the last channel hid the others (review, 21st session)
                name = sch.name if sch else ""
                row["types"][name] = row["types"].get(name, 0) + n
                row["count"] += n
                row["type"] = " | ".join(row["types"])
            for row in topics.values():   # the per-type counts only where there are several
                if len(row["types"]) == 1:
                    del row["types"]
    except READ_ERRORS as exc:
        raise _unreadable(path, exc) from None
    return {"path": str(p), "bytes": p.stat().st_size, "messages": st.message_count,
            "start_ns": st.message_start_time, "end_ns": st.message_end_time,
            "duration_s": (st.message_end_time - st.message_start_time) / 1e9 if st.message_count else 0.0,
            "topics": dict(sorted(topics.items()))}
