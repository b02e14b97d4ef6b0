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
- every field of every protobuf schema of the stack's messages has a comment, and the time and
  position fields name their unit;
- the events are `foxglove.Log` (a level and a message each); the robot in 3D is Foxglove's
  `foxglove.SceneUpdate` and `foxglove.FrameTransform`, every transform's end effector at a state's
  position;
- the file describes itself: a metadata record `robot-stack` with the run, the preset, the program's
  version, the kernel, the CPU model and whether the kernel is real-time, all as report.json says, and
  the attachment config.toml holding the config of the report's config.toml, and the attachment
  report.json holding report.json but for what only the closed file knows (recording.bytes,
  recording.complete, recording.error); a recovered report (`stack-tools recover` of a killed run,
  marked `recovered`) has no such attachment.
Exits 0 when all hold, 1 with the list of what failed, 2 on bad usage.
"""

import json
import os
import sys
import tomllib

from google.protobuf import descriptor_pb2
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

UNITS = {"ipc_types.PlantState": {"t": ", s.", "x": ", m.", "tau": ", N m."}}
FOXGLOVE = {"/robot/scene": "foxglove.SceneUpdate", "/robot/tf": "foxglove.FrameTransform"}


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
        if schema.name.startswith("foxglove."):
            if schema.name not in FOXGLOVE.values():
                failures.append(f"{ch.topic}: schema {schema.name}")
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
    modes, positions, end_effectors = set(), set(), []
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
            positions.add(tuple(value["x"]))
        if topic in FOXGLOVE and schema.name != FOXGLOVE[topic]:
            failures.append(f"{topic}: schema {schema.name}")
        if topic == "/robot/tf" and value.get("child_frame_id") == "end_effector":
            t = value["translation"]
            end_effectors.append((t.get("x", 0.0), t.get("y", 0.0)))
        if topic == "/supervisor/events" and not ("level" in value and "message" in value):
            failures.append(f"{topic}: not a foxglove.Log: {value}")
    rec = report["recording"]
    if counts != rec["messages"]:
        failures.append(f"messages per channel {counts}, the report says {rec['messages']}")
    expected = report["counts"]["states_received"] - rec["dropped"].get("/plant/state", 0)
    if counts.get("/plant/state") != expected:
        failures.append(f"/plant/state: {counts.get('/plant/state')} states, expected {expected}")
    if not end_effectors:
        failures.append("/robot/tf: no end-effector transform")
    stray = [e for e in end_effectors if e not in positions]
    if stray:
        failures.append(f"/robot/tf: {len(stray)} end effectors at no state's position: {stray[:3]}")
    if not modes or not all(isinstance(m, str) and m.isidentifier() for m in modes):
        failures.append(f"/plant/state.mode is not read by name: {modes}")
    return counts


def check_description(reader, report, report_dir, failures):
    """The metadata record and the config attachment, against report.json and config.toml."""
    meta = [m.metadata for m in reader.iter_metadata() if m.name == "robot-stack"]
    if len(meta) != 1:
        failures.append(f"{len(meta)} metadata records robot-stack, expected 1")
    else:
        m, run = meta[0], report["metadata"]
        want = {
            "program_version": run["program_version"],
            "kernel_release": run["kernel_release"],
            "cpu_model": run["cpu_model"],
            "preempt_rt": str(run["preempt_rt"]).lower(),
            "preset": report["preset"],
        }
        for key, value in want.items():
            if m.get(key) != value:
                failures.append(f"metadata {key}: {m.get(key)!r}, report.json says {value!r}")
        if not m.get("run"):
            failures.append(f"metadata without the run: {m}")
    configs = [a for a in reader.iter_attachments() if a.name == "config.toml"]
    if len(configs) != 1:
        failures.append(f"{len(configs)} attachments config.toml, expected 1")
        return
    with open(os.path.join(report_dir, "config.toml"), "rb") as f:
        written = tomllib.load(f)
    if tomllib.loads(configs[0].data.decode()) != written:
        failures.append("the attached config.toml is not the report's config.toml")
    check_report_attachment(reader, report, failures)


def check_report_attachment(reader, report, failures):
    """The attachment report.json: the report, but for what only the closed file knows. A recovered
    report (a killed run's, rebuilt by `stack-tools recover`) has none: the recording was cut before
    its end."""
    attached = [a for a in reader.iter_attachments() if a.name == "report.json"]
    if "recovered" in report:
        if attached:
            failures.append("a recovered run's recording has a report.json attached")
        return
    if len(attached) != 1:
        failures.append(f"{len(attached)} attachments report.json, expected 1")
        return
    if attached[0].media_type != "application/json":
        failures.append(f"report.json attached as {attached[0].media_type!r}")
    theirs = json.loads(attached[0].data.decode())
    ours = json.loads(json.dumps(report))
    for r in (theirs, ours):
        for key in ("bytes", "complete", "error"):
            (r.get("recording") or {}).pop(key, None)
    if theirs != ours:
        diff = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
        failures.append(f"the attached report.json differs from report.json in {diff}")


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    report_dir = sys.argv[1]
    path = os.path.join(report_dir, "report.json")
    if not os.path.exists(path):
        print(f"mcap_check: {path}: no report.json (a killed run: `stack-tools recover "
              f"{report_dir}` rebuilds one)", file=sys.stderr)
        return 1
    with open(path, encoding="utf-8") as f:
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
        check_description(reader, report, report_dir, failures)
    for failure in failures:
        print(f"mcap_check: {failure}", file=sys.stderr)
    print(f"mcap_check: {sum(counts.values())} messages in {len(counts)} channels, "
          f"{len(failures)} failures")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
