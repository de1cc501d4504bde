"""recorder node: subscribed topics -> an MCAP bag.

Parameters: output (path, default bags/<time>.mcap), topics (list; empty = every topic the
master knows, re-checked each second), compression (zstd|lz4|none).
Messages are validated on receipt (malformed ones are counted and not recorded) and
written byte for byte as they arrived. A message the bag cannot hold (e.g. a negative
pub_time_ns) is skipped and counted (`skipped`, `somv2v topic list`); the recording goes on.
Stopping (Ctrl-C/SIGTERM) finishes the file. The open chunk is flushed every second, so a
SIGKILLed recorder loses about a second at most (`somv2v bag recover` reads the rest). An
existing output file is never overwritten (a respawned recorder must not destroy the bag of
the one that died): the new recording gets a numbered name beside it. A bag file removed while
being recorded (or its folder) is written back, everything so far, and the recording goes on
there (checked each second; an error line says so).
"""
from __future__ import annotations

import logging
import os
import time

from pathlib import Path

from runtime import master
from runtime.bag import BagError, BagWriter, check_compression
from runtime.introspect import topics_table
from runtime.params import check_known, get, params_checked
from runtime.transport import Node, full_name

log = logging.getLogger("recorder")
KNOWN = {"output", "topics", "compression"}


def free_name(output: str) -> str:
    """output, or output with -1, -2, ... before the suffix if that file exists already."""
    p = Path(output)
    i = 0
    while p.exists():
        i += 1
        p = Path(output).with_name(f"{Path(output).stem}-{i}{Path(output).suffix}")
    if i:
        log.warning("%s exists; recording to %s instead", output, p)
    return str(p)


def _size(path) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    output = get(params, "output", time.strftime("bags/%Y%m%d-%H%M%S.mcap"), str, name)
    topics = get(params, "topics", [], list, name)
    # a relative name is in the root namespace, as in ROS 2 (`Car1/lidar` is /Car1/lidar): recorded nothing, silently
    topics = [full_name(t) for t in topics]
    told: set = set()
    compression = get(params, "compression", "zstd", str, name)
    check_compression(compression)   # BagWriter checks it too, but check mode stops before it opens the file
    params_checked()
    output = free_name(output)
    writer = BagWriter(output, compression)
    node = Node(name, remaps)
    node.counters["skipped"] = 0
    types: dict[str, str] = {}

    def discover():
        rep = master.request({"op": "list"}, node.master_uri, 300)
        if not rep:
            return
        for topic, row in topics_table(rep["nodes"]).items():
            if topic in types or not row["publishers"] or (topics and topic not in topics):
                continue
            types[topic] = row["type"]
            # any type: each message is written under its own (a publisher of another type on the topic, a rogue
            # or a misconfigured node, made the recorder drop every real message on it: a fault probe, 21st
            # session)
            node.subscribe(topic, None)
            if len(row["types"]) > 1:
                log.warning("%s has publishers of different types (%s): recording each message under its own "
                            "type", topic, ", ".join(f"{ty} from {n}" for n, ty in row["publisher_types"].items()))
            log.info("recording %s (%s)", topic, row["type"] or "|".join(row["types"]) or "?")
        for topic in topics:   # said once a topic: a typo records nothing forever otherwise (a probe, twentieth session)
            if topic not in types and topic not in told:
                told.add(topic)
                log.warning("no publisher of %s yet: it is recorded once one appears (`somv2v topic list` shows "
                            "what is published)", topic)

    log.info("writing %s", output)
    failed = False
    try:
        discover()
        node.timer(1.0, discover)
        def flush():
            writer.flush()
            was = writer.path
            try:
                moved = writer.keep_linked(free_name)
            except OSError as exc:   # the folder cannot be made again, a full disk: go on, try again in a second
                n = node.count("relink_failures")
                if n == 1 or n % 60 == 0:
                    log.error("%s was removed while recording, and writing it back failed (%s); recording goes on "
                              "into the removed file, trying again each second", was, exc.strerror or exc)
                return
            if moved is not None:
                log.error("%s was removed (or replaced) while recording: its %d messages so far are written back to "
                          "%s, and the recording goes on there", was, writer.count, moved)
        node.timer(1.0, flush)
        node.keep_raw = True  # poll() then returns the payload bytes alongside the decoded message
        while not should_stop():
            for topic, (msg, payload), recv_ns in node.poll(0.1):
                try:
                    writer.write(topic, type(msg).__name__, payload, recv_ns, msg.header.pub_time_ns, msg.header.seq)
                except BagError as exc:
                    n = node.count("skipped")
                    if n <= 3 or n % 100 == 0:
                        log.warning("skipped message #%d: %s", n, exc)
    except OSError as exc:
        failed = True
        if exc.filename is None:   # a write or flush (a full disk): say which file, as the runner prints it
            raise OSError(exc.errno, exc.strerror or str(exc), str(writer.path)) from None
        raise
    finally:
        close_error = None
        try:
            writer.close()
        except OSError as exc:
            close_error = exc
            log.error("could not finish %s: %s (recover what it holds with `somv2v bag recover %s -o ...`)",
                      writer.path, exc.strerror or exc, writer.path)
        broken = failed or close_error is not None
        if broken and (writer.count == 0 or _size(writer.path) == 0) and not writer.gone():
            # nothing in it to recover: a recorder respawned onto a full disk left one empty rec-N.mcap a try (the
            # messages handed to the writer before its first flush failed never reached the disk: a bag review)
            # (only if the path is still our file: after a move another file may hold the old name)
            Path(writer.path).unlink(missing_ok=True)
        dropped = sum(s.dropped for s in node.subs.values())
        node.close()
        if broken:   # the count is of messages handed to the writer: the chunk being written when it failed is lost
            log.info("%d messages were given to %s before the error (%d skipped); `somv2v bag recover` keeps those "
                     "that reached the disk", writer.count, writer.path, node.counters["skipped"])
        else:
            log.info("wrote %d messages to %s (%d skipped)", writer.count, writer.path, node.counters["skipped"])
        if dropped:
            # the bus lost them before the recorder got them (a slow disk, a paused process: the high-water marks
            # drop the newest); `topic list` showed it while recording, and the bag's holes were said nowhere after
            # (by the spec's seq, +1 a message: a publisher that skips numbers itself is counted here too)
            log.warning("%d messages are missing by their seq numbers, lost on the bus before they reached the "
                        "recorder: %s has holes (`dropped` in `somv2v topic list` while recording)", dropped,
                        writer.path)
    if close_error is not None:   # a stop whose bag could not be finished is not a success (exit status 1)
        raise OSError(close_error.errno, close_error.strerror or str(close_error), str(writer.path))
