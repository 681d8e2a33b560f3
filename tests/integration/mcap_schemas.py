"""Check that every message of an MCAP file validates against its channel's recorded schema:
protobuf messages decode with the recorded FileDescriptorSet (google.protobuf), JSON messages
validate with jsonschema. Shared by the unit and integration tests."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def proto_class(name: str, fds: bytes) -> type:
    """The message class ``name`` of a serialised FileDescriptorSet (a fresh pool each time:
    nothing comes from a registry the test did not read from the file)."""
    fds_msg = descriptor_pb2.FileDescriptorSet.FromString(fds)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds_msg.file)
    while pending:  # add files after their dependencies
        progress = False
        for f in list(pending):
            try:
                pool.Add(f)
            except TypeError:
                continue
            pending.remove(f)
            progress = True
        if not progress:
            for f in pending:
                pool.Add(f)
            break
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decode_proto(name: str, fds: bytes, data: bytes) -> Any:
    """Decode ``data`` as message ``name`` of the FileDescriptorSet ``fds``; every byte must
    be understood (no unknown fields)."""
    msg = proto_class(name, fds).FromString(data)
    assert msg.ByteSize() == len(data), (name, "unknown fields")
    return msg


def validate_mcap(path: Path) -> Counter[str]:
    """Validate every message of ``path``; returns messages per topic. AssertionError naming
    the first message that does not validate."""
    counts: Counter[str] = Counter()
    classes: dict[int, type] = {}
    validators: dict[int, Any] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] += 1
            enc = channel.message_encoding
            if enc == "protobuf":
                assert schema is not None and schema.encoding == "protobuf", channel.topic
                if schema.id not in classes:
                    classes[schema.id] = proto_class(schema.name, schema.data)
                msg = classes[schema.id].FromString(message.data)
                assert msg.ByteSize() == len(message.data), (channel.topic, "unknown fields")
            elif enc == "json":
                assert schema is not None and schema.encoding == "jsonschema", channel.topic
                if schema.id not in validators:
                    doc = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(doc)
                    validators[schema.id] = jsonschema.Draft202012Validator(doc)
                errors = list(validators[schema.id].iter_errors(json.loads(message.data)))
                assert not errors, (channel.topic, errors[0].message)
            else:
                assert enc == "application/octet-stream" and channel.schema_id == 0, channel.topic
    return counts
