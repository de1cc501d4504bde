"""recorder node: subscribed topics -> an MCAP bag.

Parameters: output (path, default bags/<time>.mcap), topics (list; empty = every topic the
master knows, re-checked each second), compression (zstd|lz4|none).
Messages are validated on receipt (malformed ones are counted and not recorded) and
written byte for byte as they arrived. Stopping (Ctrl-C/SIGTERM) finishes the file.
"""
from __future__ import annotations

import logging
import time

from runtime import master
from runtime.bag import BagWriter
from runtime.introspect import topics_table
from runtime.params import check_known, get
from runtime.transport import Node

log = logging.getLogger("recorder")
KNOWN = {"output", "topics", "compression"}


def main(params, remaps, name, should_stop):
    check_known(params, KNOWN, name)
    output = get(params, "output", time.strftime("bags/%Y%m%d-%H%M%S.mcap"), str, name)
    topics = get(params, "topics", [], list, name)
    writer = BagWriter(output, get(params, "compression", "zstd", str, name))
    node = Node(name, remaps)
    types: dict[str, str] = {}

    def discover():
        rep = master.request({"op": "list"}, node.master_uri, 300)
        if not rep:
            return
        for topic, row in topics_table(rep["nodes"]).items():
            if topic in types or not row["publishers"] or (topics and topic not in topics):
                continue
            types[topic] = row["type"]
            node.subscribe(topic, row["type"])
            log.info("recording %s (%s)", topic, row["type"])

    log.info("writing %s", output)
    try:
        discover()
        node.timer(1.0, discover)
        node.keep_raw = True  # poll() then returns the payload bytes alongside the decoded message
        while not should_stop():
            for topic, (msg, payload), recv_ns in node.poll(0.1):
                writer.write(topic, type(msg).__name__, payload, recv_ns, msg.header.pub_time_ns, msg.header.seq)
    finally:
        writer.close()
        node.close()
        log.info("wrote %d messages to %s", writer.count, output)
