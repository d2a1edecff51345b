"""Reads a MinNav recording with the independent Python `mcap` reader and checks every
Foxglove message against Foxglove's own schema definitions (the `foxglove-schemas-protobuf`
package): same field names at every level, times as {sec, nsec}, bytes as base64.

Usage: read_mcap.py FILE.mcap. Prints a JSON object {topic: message count} on success;
exits 1 with the reason otherwise."""

import base64
import json
import sys

from google.protobuf.descriptor import FieldDescriptor
from mcap.reader import make_reader

import foxglove_schemas_protobuf.CompressedImage_pb2 as compressed_image
import foxglove_schemas_protobuf.FrameTransform_pb2 as frame_transform
import foxglove_schemas_protobuf.ImageAnnotations_pb2 as image_annotations
import foxglove_schemas_protobuf.PoseInFrame_pb2 as pose_in_frame
import foxglove_schemas_protobuf.RawImage_pb2 as raw_image

FOXGLOVE = {
    "foxglove.RawImage": raw_image.RawImage.DESCRIPTOR,
    "foxglove.CompressedImage": compressed_image.CompressedImage.DESCRIPTOR,
    "foxglove.ImageAnnotations": image_annotations.ImageAnnotations.DESCRIPTOR,
    "foxglove.PoseInFrame": pose_in_frame.PoseInFrame.DESCRIPTOR,
    "foxglove.FrameTransform": frame_transform.FrameTransform.DESCRIPTOR,
}


def fail(msg):
    print(msg, file=sys.stderr)
    sys.exit(1)


def check(value, desc, path):
    """`value` (parsed JSON) must have exactly the fields of protobuf message `desc`."""
    if desc.full_name == "google.protobuf.Timestamp":
        if set(value) != {"sec", "nsec"} or not all(isinstance(value[k], int) for k in value):
            fail(f"{path}: time must be {{sec, nsec}} integers, got {value}")
        return
    if not isinstance(value, dict):
        fail(f"{path}: expected an object for {desc.full_name}, got {value!r}")
    want = {f.name for f in desc.fields}
    if set(value) != want:
        fail(f"{path}: fields {sorted(value)} differ from {desc.full_name}'s {sorted(want)}")
    for f in desc.fields:
        v = value[f.name]
        repeated = f.is_repeated
        items = v if repeated else [v]
        if repeated and not isinstance(v, list):
            fail(f"{path}.{f.name}: expected an array")
        for i, item in enumerate(items):
            p = f"{path}.{f.name}[{i}]" if repeated else f"{path}.{f.name}"
            if f.type == FieldDescriptor.TYPE_MESSAGE:
                check(item, f.message_type, p)
            elif f.type == FieldDescriptor.TYPE_BYTES:
                base64.b64decode(item, validate=True)
            elif f.type == FieldDescriptor.TYPE_STRING:
                if not isinstance(item, str):
                    fail(f"{p}: expected a string")
            elif f.type == FieldDescriptor.TYPE_ENUM:
                if item not in [e.number for e in f.enum_type.values]:
                    fail(f"{p}: {item} is not a {f.enum_type.full_name} value")
            elif not isinstance(item, (int, float)) or isinstance(item, bool):
                fail(f"{p}: expected a number, got {item!r}")


def main():
    counts = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section")
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema is None or schema.name not in FOXGLOVE:
                continue
            if schema.encoding != "jsonschema" or channel.message_encoding != "json":
                fail(f"{channel.topic}: encodings {schema.encoding}/{channel.message_encoding}")
            msg = json.loads(message.data)
            check(msg, FOXGLOVE[schema.name], channel.topic)
            if schema.name == "foxglove.CompressedImage":
                data = base64.b64decode(msg["data"])
                magic = {"png": b"\x89PNG", "jpeg": b"\xff\xd8"}[msg["format"]]
                if not data.startswith(magic):
                    fail(f"{channel.topic}: data is not {msg['format']}")
            if schema.name == "foxglove.RawImage":
                if len(base64.b64decode(msg["data"])) != msg["step"] * msg["height"]:
                    fail(f"{channel.topic}: data size is not step * height")
        stats = summary.statistics
        if stats is None or stats.message_count != sum(counts.values()):
            fail(f"statistics count {stats and stats.message_count} != {sum(counts.values())} read")
    print(json.dumps(counts, sort_keys=True))


main()
