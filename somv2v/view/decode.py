"""Decode what Foxglove receives: protobuf messages from their schema (a FileDescriptorSet), or JSON.

Used by the tests (WebSocket client, MCAP export) and the docs figure: it proves the bytes
are self-describing, as a Foxglove app needs them to be.
"""
from __future__ import annotations

import json


class SchemaDecoder:
    def __init__(self):
        from google.protobuf import descriptor_pb2, descriptor_pool
        self._pb2, self._pool, self._classes = descriptor_pb2, descriptor_pool.DescriptorPool(), {}

    def decode(self, schema_name: str, encoding: str, schema_data: bytes, payload: bytes):
        """A protobuf message object, or a dict for JSON."""
        if encoding in ("json", "jsonschema"):
            return json.loads(payload)
        if encoding != "protobuf":
            raise ValueError(f"schema {schema_name}: encoding {encoding!r} is not protobuf or json")
        cls = self._classes.get(schema_name)
        if cls is None:
            from google.protobuf import message_factory
            fds = self._pb2.FileDescriptorSet.FromString(schema_data)
            for f in fds.file:
                try:
                    self._pool.FindFileByName(f.name)
                except KeyError:
                    self._pool.Add(f)
            cls = self._classes[schema_name] = message_factory.GetMessageClass(
                self._pool.FindMessageTypeByName(schema_name))
        return cls.FromString(payload)


def read_mcap(path, topics=None):
    """Yield (topic, schema name, log_time_ns, decoded message) of a Foxglove MCAP."""
    from mcap.reader import make_reader
    dec = SchemaDecoder()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=topics):
            enc = channel.message_encoding if channel.message_encoding == "json" else schema.encoding
            yield channel.topic, schema.name, message.log_time, dec.decode(schema.name, enc, schema.data, message.data)
