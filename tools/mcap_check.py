#!/usr/bin/env python3
"""Reads a run's recording with the official Python readers, as a Foxglove user would, and checks it
against the run's report.

    mcap_check.py REPORT_DIR

Needs `mcap` and `mcap-protobuf-support` (pip). Checks, each printed as it fails:
- the file's summary has chunks and none starts at time 0 (the timeline starts at the first message);
- every channel has a schema, and every message decodes with it (protobuf through its descriptor set,
  JSON through json);
- the messages of each channel are in time order;
- every channel holds what report.json's `recording.messages` says, and /plant/state holds every state
  the supervisor received minus those it counted as dropped;
- the enums read by name (`mode` of a state is a name, not a number);
- every field of every protobuf schema has a comment, and the time and position fields name their unit;
- the events are `foxglove.Log` (a level and a message each).
Exits 0 when all hold, 1 with the list of what failed, 2 on bad usage.
"""

import json
import os
import sys

from google.protobuf import descriptor_pb2
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

UNITS = {"ipc_types.PlantState": {"t": ", s.", "x": ", m.", "tau": ", N m."}}


def field_comments(schema):
    """name -> leading comment of each field of a protobuf schema's first message."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data).file
    msg = files[0].message_type[0]
    comments = {
        tuple(loc.path): loc.leading_comments.strip()
        for loc in files[0].source_code_info.location
    }
    return {f.name: comments.get((4, 0, 2, i), "") for i, f in enumerate(msg.field)}


def check_schemas(reader, failures):
    for ch in reader.get_summary().channels.values():
        schema = reader.get_summary().schemas.get(ch.schema_id)
        if schema is None:
            failures.append(f"{ch.topic}: no schema")
            continue
        if schema.encoding != "protobuf":
            continue
        comments = field_comments(schema)
        for name, comment in comments.items():
            if not comment:
                failures.append(f"{ch.topic}.{name}: no comment")
        for name, unit in UNITS.get(schema.name, {}).items():
            if unit not in comments.get(name, ""):
                failures.append(f"{ch.topic}.{name}: '{comments.get(name)}' has no unit {unit}")


def decode(schema, channel, message, protobuf):
    """(the message as a dict, the name of its `mode` enum value or None)."""
    if channel.message_encoding != "protobuf":
        return json.loads(message.data), None
    msg = protobuf.decoder_for("protobuf", schema)(message.data)
    mode = msg.DESCRIPTOR.fields_by_name.get("mode")
    name = None
    if mode is not None and mode.enum_type is not None:
        name = mode.enum_type.values_by_number[getattr(msg, "mode")].name
    return MessageToDict(msg, preserving_proto_field_name=True), name


def check_messages(reader, report, failures):
    protobuf = DecoderFactory()
    counts, last = {}, {}
    modes = set()
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        topic = channel.topic
        try:
            value, mode = decode(schema, channel, message, protobuf)
        except Exception as e:  # noqa: BLE001: any decoding failure is a finding
            failures.append(f"{topic}: a message that does not decode: {e!r}")
            continue
        if message.log_time < last.get(topic, 0):
            failures.append(f"{topic}: {message.log_time} after {last[topic]}")
        last[topic] = message.log_time
        counts[topic] = counts.get(topic, 0) + 1
        if topic == "/plant/state":
            modes.add(mode)
        if topic == "/supervisor/events" and not ("level" in value and "message" in value):
            failures.append(f"{topic}: not a foxglove.Log: {value}")
    rec = report["recording"]
    if counts != rec["messages"]:
        failures.append(f"messages per channel {counts}, the report says {rec['messages']}")
    expected = report["counts"]["states_received"] - rec["dropped"]["/plant/state"]
    if counts.get("/plant/state") != expected:
        failures.append(f"/plant/state: {counts.get('/plant/state')} states, expected {expected}")
    if not modes or not all(isinstance(m, str) and m.isidentifier() for m in modes):
        failures.append(f"/plant/state.mode is not read by name: {modes}")
    return counts


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    report_dir = sys.argv[1]
    with open(os.path.join(report_dir, "report.json"), encoding="utf-8") as f:
        report = json.load(f)
    failures = []
    with open(os.path.join(report_dir, "run.mcap"), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            failures.append("no summary or no chunk index")
        else:
            for c in summary.chunk_indexes:
                if c.message_start_time == 0:
                    failures.append(f"a chunk starts at time 0 (at offset {c.chunk_start_offset})")
        check_schemas(reader, failures)
        counts = check_messages(reader, report, failures)
    for failure in failures:
        print(f"mcap_check: {failure}", file=sys.stderr)
    print(f"mcap_check: {sum(counts.values())} messages in {len(counts)} channels, "
          f"{len(failures)} failures")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
