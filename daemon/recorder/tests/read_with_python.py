"""Reads a teleopd recording with the PyPI `mcap` package (1.6.0) and checks
every JSON channel against its JSON Schema (type, required fields,
additionalProperties, item counts), every CDR JointState's header, and every
foxglove.RawImage (decoded by `mcap-protobuf-support` from the file's own
FileDescriptorSet).

Usage: read_with_python.py FILE.mcap   (prints `messages=N channels=M images=K`)
"""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def validate(schema, v, path):
    types = schema.get("type")
    if isinstance(types, str):
        types = [types]
    checks = {
        "object": lambda x: isinstance(x, dict),
        "array": lambda x: isinstance(x, list),
        "integer": lambda x: isinstance(x, int) and not isinstance(x, bool),
        "number": lambda x: isinstance(x, (int, float)) and not isinstance(x, bool),
        "string": lambda x: isinstance(x, str),
        "boolean": lambda x: isinstance(x, bool),
    }
    if types and not any(checks[t](v) for t in types):
        raise ValueError(f"{path}: {v!r} is not {types}")
    if isinstance(v, dict):
        for r in schema.get("required", []):
            if r not in v:
                raise ValueError(f"{path}: missing {r}")
        props = schema.get("properties", {})
        for k, x in v.items():
            if k in props:
                validate(props[k], x, f"{path}.{k}")
            elif schema.get("additionalProperties") is False:
                raise ValueError(f"{path}: unexpected {k}")
    if isinstance(v, list):
        if "maxItems" in schema and len(v) > schema["maxItems"]:
            raise ValueError(f"{path}: too many items")
        if "minItems" in schema and len(v) < schema["minItems"]:
            raise ValueError(f"{path}: too few items")
        for i, x in enumerate(v):
            validate(schema.get("items", {}), x, f"{path}[{i}]")


def main(path):
    n = 0
    images = 0
    protobuf = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, "no summary"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert "teleopd.session" in meta and "teleopd.gaps" in meta, meta.keys()
        schemas = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                s = schemas.setdefault(schema.id, json.loads(schema.data))
                validate(s, json.loads(message.data), channel.topic)
                if schema.name.startswith("teleopd."):
                    n += 1
            elif channel.message_encoding == "cdr":
                assert schema.name == "sensor_msgs/msg/JointState"
                assert message.data[:4] == b"\x00\x01\x00\x00"
                sec, nsec = struct.unpack_from("<iI", message.data, 4)
                assert sec * 10**9 + nsec == message.publish_time
            elif channel.message_encoding == "protobuf":
                assert schema.name == "foxglove.RawImage", schema.name
                if schema.id not in decoders:
                    decoders[schema.id] = protobuf.decoder_for("protobuf", schema)
                img = decoders[schema.id](message.data)
                assert img.step * img.height == len(img.data), channel.topic
                assert img.step >= img.width, channel.topic
                assert img.encoding, channel.topic
                stamp = img.timestamp.seconds * 10**9 + img.timestamp.nanos
                assert stamp == message.publish_time, (stamp, message.publish_time)
                images += 1
            else:
                raise ValueError(f"unexpected encoding {channel.message_encoding}")
    print(f"messages={n} channels={len(summary.channels)} images={images}")


if __name__ == "__main__":
    main(sys.argv[1])
