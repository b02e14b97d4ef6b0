use super::*;
use ipc_types::{ControlCommand, Heartbeat, ImpedanceProfile, PlantState};

/// The protobuf of `msg`, read back as JSON, is its recorded JSON (a null: no field).
fn round_trip<T: Serialize + schemars::JsonSchema>(msg: &T) -> Value {
    let schema = ProtoSchema::of::<T>().unwrap();
    let mut out = Vec::new();
    schema.encode(msg, &mut out).unwrap();
    let back = Decoder::new(&schema.name, "protobuf", &schema.descriptor)
        .unwrap()
        .decode(&out)
        .expect("decodes");
    let json = serde_json::to_value(msg).unwrap();
    for (k, v) in json.as_object().unwrap() {
        assert_eq!(&back[k], v, "{k}: {back} against {json}");
    }
    for k in back.as_object().unwrap().keys() {
        assert!(json.get(k).is_some(), "{k} is not recorded in JSON");
    }
    back
}

#[test]
fn every_recorded_message_reads_back_as_its_json() {
    let mut st = PlantState::new();
    st.seq = 12_345;
    st.t = 12.345;
    st.x = [0.075, -0.65];
    st.v = [-0.0, 1e-300];
    st.tick_ns = u64::MAX - 1;
    st.brake_seq = u64::MAX; // none: null in JSON, no field here
    st.applied_command_seq = 0; // some(0): present
    st.mode = ipc_types::DriveMode::Braking.wire();
    st.saturated_ticks = [0, 7];
    let back = round_trip(&st);
    assert!(back.get("brake_seq").is_none(), "{back}");
    assert_eq!(back["applied_command_seq"], 0);
    assert_eq!(back["mode"], "Braking");
    st.mode = 200; // not a wire value: recorded as `unknown`
    assert_eq!(round_trip(&st)["mode"], "unknown");
    let mut cmd = ControlCommand::new();
    cmd.u = [f64::MAX, f64::MIN_POSITIVE];
    cmd.impedance_seq = 3;
    round_trip(&cmd);
    round_trip(&ImpedanceProfile::new());
    let mut hb = Heartbeat::new(ipc_types::Process::Estimator);
    hb.fifo = 1;
    let back = round_trip(&hb);
    assert_eq!(back["process"], "estimator");
    assert_eq!(back["fifo"], true);
}

#[test]
fn the_descriptor_carries_units_enums_and_presence() {
    let schema = ProtoSchema::of::<PlantState>().unwrap();
    assert_eq!(schema.name, "ipc_types.PlantState");
    let set: FileDescriptorSet = prost::Message::decode(&schema.descriptor[..]).unwrap();
    let file = &set.file[0];
    let msg = &file.message_type[0];
    let t = msg.field.iter().position(|f| f.name() == "t").unwrap();
    let comments = &file.source_code_info.as_ref().unwrap().location;
    let of_t = comments
        .iter()
        .find(|l| l.path == [4, 0, 2, t as i32])
        .unwrap();
    assert!(of_t.leading_comments().contains("Simulated time, s."));
    let brake_seq = msg.field.iter().find(|f| f.name() == "brake_seq").unwrap();
    assert!(brake_seq.proto3_optional());
    let mode = msg.nested_type.iter().find(|m| m.name() == "Mode").unwrap();
    let names: Vec<&str> = mode.enum_type[0].value.iter().map(|v| v.name()).collect();
    assert_eq!(names, ["Running", "Braking", "Held", "unknown"]);
    assert!(msg.field.iter().all(|f| f.name() != "_pad"));
}

#[test]
fn a_message_is_a_third_of_its_json() {
    let mut st = PlantState::new();
    st.t = 1.234_567_890_123;
    st.x = [0.075_123_456_789, 0.650_123_456_789];
    st.tick_ns = 44_027_468_309_239;
    st.wake_ns = st.tick_ns + 186;
    st.publish_ns = st.tick_ns + 420;
    st.next_tick_ns = st.tick_ns + 100_000;
    let mut out = Vec::new();
    ProtoSchema::of::<PlantState>()
        .unwrap()
        .encode(&st, &mut out)
        .unwrap();
    let json = serde_json::to_vec(&st).unwrap();
    assert!(
        out.len() * 3 < json.len(),
        "{} against {}",
        out.len(),
        json.len()
    );
}

#[test]
fn a_schema_that_protobuf_cannot_hold_is_refused_by_name() {
    let refused = |props: Value, why: &str| {
        let s = serde_json::json!({"title": "Bad", "properties": props});
        let e = ProtoSchema::from_json_schema(&s).unwrap_err();
        let e = e.to_string();
        assert!(e.contains("Bad") && e.contains(why), "{e}");
    };
    let n = FIELD_NUMBER;
    refused(
        serde_json::json!({"name": {"type": "string", n: 1}}),
        "name: no protobuf type",
    );
    refused(
        serde_json::json!({"t": {"type": "number"}}),
        "t: no protobuf number",
    );
    refused(
        serde_json::json!({"t": {"type": "number", n: 19_000}}),
        "t: no protobuf number",
    );
    refused(
        serde_json::json!({"a": {"type": "number", n: 2}, "b": {"type": "boolean", n: 2}}),
        "fields a and b both have number 2",
    );
}

/// A field added (here one whose name sorts first) renumbers no other: a message of the new schema
/// reads with the old descriptor, every old field as it was.
#[test]
fn a_field_added_renumbers_no_other() {
    let n = FIELD_NUMBER;
    let old = serde_json::json!({"title": "M", "properties": {
        "b": {"type": "number", n: 1}, "d": {"type": "integer", "format": "uint64", n: 2}}});
    let mut new = old.clone();
    new["properties"]["a"] = serde_json::json!({"type": "number", n: 3});
    let (old, new) = (
        ProtoSchema::from_json_schema(&old).unwrap(),
        ProtoSchema::from_json_schema(&new).unwrap(),
    );
    #[derive(Serialize)]
    struct M {
        a: f64,
        b: f64,
        d: u64,
    }
    let mut out = Vec::new();
    new.encode(
        &M {
            a: 1.5,
            b: -2.25,
            d: 7,
        },
        &mut out,
    )
    .unwrap();
    let read = |s: &ProtoSchema| {
        Decoder::new(&s.name, "protobuf", &s.descriptor)
            .unwrap()
            .decode(&out)
            .unwrap()
    };
    assert_eq!(read(&old), serde_json::json!({"b": -2.25, "d": 7}));
    assert_eq!(
        read(&new),
        serde_json::json!({"a": 1.5, "b": -2.25, "d": 7})
    );
}
