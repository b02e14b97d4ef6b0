//! Protobuf for the recorded `ipc-types` messages (the states, commands, profiles and heartbeats:
//! some 20 000 messages a second at 10 kHz). The descriptor is built from the type's JSON Schema
//! (schemars), so names, units (the doc comments, as the fields' comments) and enums stay in one
//! place; the encoder is a serde serializer over the same `Serialize` the JSON used
//! (`ipc_types::recorded`: enums by name, flags as booleans, a u64::MAX "none" absent, no padding),
//! writing protobuf's wire format with `prost`'s primitives. [`Decoder`] reads any recorded channel
//! back as JSON (prost-reflect for protobuf).

use prost::encoding::{WireType, encode_key, encode_varint};
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::source_code_info::Location;
use prost_types::{
    DescriptorProto, EnumDescriptorProto, EnumValueDescriptorProto, FieldDescriptorProto,
    FileDescriptorProto, FileDescriptorSet, OneofDescriptorProto, SourceCodeInfo,
};
use serde::Serialize;
use serde_json::Value;

/// The package of the recorded messages' descriptors.
const PACKAGE: &str = "ipc_types";

/// The scalar type of a field (or of a repeated field's elements).
#[derive(Clone, Debug, PartialEq)]
enum Kind {
    Double,
    Uint64,
    Uint32,
    Bool,
    /// A wire enum, by its names (their index is the protobuf number).
    Enum(Vec<String>),
}

#[derive(Clone, Debug)]
struct Field {
    name: String,
    number: u32,
    kind: Kind,
    repeated: bool,
    /// Explicit presence (proto3 `optional`): a JSON `null` (a "none") is left out.
    optional: bool,
}

/// One message type's protobuf: its full name, its descriptor set, and how to encode it.
#[derive(Clone, Debug)]
pub struct ProtoSchema {
    /// The full message name (`ipc_types.PlantState`), the MCAP and Foxglove schema name.
    pub name: String,
    /// The encoded `FileDescriptorSet` (what MCAP and Foxglove take as a protobuf schema).
    pub descriptor: Vec<u8>,
    /// Sorted by name (their numbers are their own).
    fields: Vec<Field>,
    /// The field the n-th `serialize_field` call named last time, by the address and length of
    /// its `&'static str` key (serde gives a struct's fields in one order, so a binary search by
    /// name runs once per field, not once per message).
    seen: Vec<std::cell::Cell<(usize, usize, usize)>>,
}

impl ProtoSchema {
    /// The protobuf of `T`, from its JSON Schema: a flat object of numbers, integers, booleans,
    /// string enums, nullable integers and arrays of those (what the recorded messages are).
    pub fn of<T: schemars::JsonSchema>() -> Result<ProtoSchema, SchemaError> {
        ProtoSchema::from_json_schema(&schemars::schema_for!(T).to_value())
    }

    fn from_json_schema(schema: &Value) -> Result<ProtoSchema, SchemaError> {
        let title = schema["title"].as_str().ok_or("a schema without a title")?;
        let props = schema["properties"]
            .as_object()
            .ok_or_else(|| format!("{title}: no properties"))?;
        let mut fields = (props.iter())
            .map(|(n, p)| field_of(n, p))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("{title}: {e}"))?;
        // The descriptor lists the fields by number, as a .proto file would.
        fields.sort_by_key(|f| f.number);
        if let Some(w) = fields.windows(2).find(|w| w[0].number == w[1].number) {
            let (a, b, n) = (&w[0].name, &w[1].name, w[0].number);
            return Err(format!("{title}: fields {a} and {b} both have number {n}").into());
        }
        let comments = |v: &Value| v["description"].as_str().map(str::to_string);
        let described: Vec<Option<String>> =
            fields.iter().map(|f| comments(&props[&f.name])).collect();
        let file = file_descriptor(title, &fields, comments(schema), &described);
        let set = FileDescriptorSet { file: vec![file] };
        fields.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(ProtoSchema {
            name: format!("{PACKAGE}.{title}"),
            descriptor: prost::Message::encode_to_vec(&set),
            seen: vec![Default::default(); fields.len()],
            fields,
        })
    }

    /// Encodes `msg` (a value of the type this schema is of) into `out`, which it clears first.
    pub fn encode<T: Serialize>(&self, msg: &T, out: &mut Vec<u8>) -> Result<(), ProtoError> {
        out.clear();
        msg.serialize(Encoder {
            schema: self,
            at: At::Message,
            out,
        })
    }

    /// The field of the `nth` `serialize_field` call of a message, named `key`.
    fn field(&self, nth: usize, key: &'static str) -> Result<&Field, ProtoError> {
        let id = (key.as_ptr() as usize, key.len());
        let seen = self.seen.get(nth);
        if let Some((p, l, i)) = seen.map(std::cell::Cell::get)
            && (p, l) == id
        {
            return Ok(&self.fields[i]);
        }
        match self.fields.binary_search_by(|f| f.name.as_str().cmp(key)) {
            Ok(i) => {
                if let Some(c) = seen {
                    c.set((id.0, id.1, i));
                }
                Ok(&self.fields[i])
            }
            Err(_) => Err(ProtoError(format!("{}: no field {key}", self.name))),
        }
    }
}

/// The JSON Schema keyword that carries a field's protobuf number (`#[schemars(extend(...))]` on
/// the field, in `ipc-types`): fixed, so that a field added or renamed renumbers no other.
pub const FIELD_NUMBER: &str = "x-protobuf-field";

/// A field of the JSON Schema `p` as the protobuf field of the number it declares.
fn field_of(name: &str, p: &Value) -> Result<Field, SchemaError> {
    let number = (p[FIELD_NUMBER].as_u64())
        .filter(|n| (1..=536_870_911).contains(n) && !(19_000..=19_999).contains(n))
        .ok_or_else(|| {
            format!(
                "field {name}: no protobuf number ({FIELD_NUMBER}: 1 to 2^29 - 1, not 19000-19999)"
            )
        })? as u32;
    let types: Vec<&str> = match &p["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    let optional = types.contains(&"null");
    let repeated = types.contains(&"array");
    let of = if repeated { &p["items"] } else { p };
    let kind = scalar_of(of).map_err(|e| format!("field {name}: {e}"))?;
    if optional && repeated {
        return Err(format!("field {name}: a nullable array").into());
    }
    Ok(Field {
        name: name.to_string(),
        number,
        kind,
        repeated,
        optional,
    })
}

fn scalar_of(p: &Value) -> Result<Kind, SchemaError> {
    if let Some(names) = p["enum"].as_array() {
        let names: Option<Vec<String>> = names.iter().map(|n| Some(n.as_str()?.into())).collect();
        return names.map(Kind::Enum).ok_or("an enum of non-strings".into());
    }
    let t = match &p["type"] {
        Value::String(t) => t.as_str(),
        Value::Array(ts) => (ts.iter().filter_map(Value::as_str))
            .find(|t| *t != "null")
            .unwrap_or(""),
        _ => "",
    };
    match (t, p["format"].as_str()) {
        ("number", _) => Ok(Kind::Double),
        ("boolean", _) => Ok(Kind::Bool),
        ("integer", Some("uint64")) => Ok(Kind::Uint64),
        ("integer", Some("uint32" | "uint16" | "uint8")) => Ok(Kind::Uint32),
        (t, f) => Err(format!("no protobuf type for {t} ({f:?})").into()),
    }
}

/// `Mode` for `mode`: the message an enum of field `name` is wrapped in.
fn camel(name: &str) -> String {
    let mut out = String::new();
    for part in name.split('_') {
        let mut c = part.chars();
        out.extend(c.next().map(|f| f.to_ascii_uppercase()));
        out.extend(c);
    }
    out
}

/// The file of message `title`: its fields, each enum in a message of its own (`Mode.Value`, so
/// that two enums' `unknown` do not clash in protobuf's scope), the descriptions as comments.
fn file_descriptor(
    title: &str,
    fields: &[Field],
    about: Option<String>,
    described: &[Option<String>],
) -> FileDescriptorProto {
    let mut msg = DescriptorProto {
        name: Some(title.into()),
        ..Default::default()
    };
    for f in fields {
        let (ty, type_name) = match &f.kind {
            Kind::Double => (Type::Double, None),
            Kind::Uint64 => (Type::Uint64, None),
            Kind::Uint32 => (Type::Uint32, None),
            Kind::Bool => (Type::Bool, None),
            Kind::Enum(names) => {
                msg.nested_type.push(enum_wrapper(&camel(&f.name), names));
                let full = format!(".{PACKAGE}.{title}.{}.Value", camel(&f.name));
                (Type::Enum, Some(full))
            }
        };
        let oneof_index = f.optional.then(|| {
            msg.oneof_decl.push(OneofDescriptorProto {
                name: Some(format!("_{}", f.name)),
                ..Default::default()
            });
            msg.oneof_decl.len() as i32 - 1
        });
        msg.field.push(FieldDescriptorProto {
            name: Some(f.name.clone()),
            number: Some(f.number as i32),
            label: Some(if f.repeated {
                Label::Repeated
            } else {
                Label::Optional
            } as i32),
            r#type: Some(ty as i32),
            type_name,
            json_name: Some(f.name.clone()),
            oneof_index,
            proto3_optional: f.optional.then_some(true),
            ..Default::default()
        });
    }
    let location = |path: Vec<i32>, text: &Option<String>| {
        (text.as_ref()).map(|t| Location {
            path,
            span: vec![0, 0, 0],
            leading_comments: Some(format!(" {}\n", t.replace('\n', " "))),
            ..Default::default()
        })
    };
    let mut locations: Vec<Location> = location(vec![4, 0], &about).into_iter().collect();
    for (i, text) in described.iter().enumerate() {
        locations.extend(location(vec![4, 0, 2, i as i32], text));
    }
    FileDescriptorProto {
        name: Some(format!("{PACKAGE}/{title}.proto")),
        package: Some(PACKAGE.into()),
        message_type: vec![msg],
        source_code_info: Some(SourceCodeInfo {
            location: locations,
        }),
        syntax: Some("proto3".into()),
        ..Default::default()
    }
}

fn enum_wrapper(name: &str, names: &[String]) -> DescriptorProto {
    let value = (names.iter().enumerate())
        .map(|(i, n)| EnumValueDescriptorProto {
            name: Some(n.clone()),
            number: Some(i as i32),
            ..Default::default()
        })
        .collect();
    DescriptorProto {
        name: Some(name.into()),
        enum_type: vec![EnumDescriptorProto {
            name: Some("Value".into()),
            value,
            ..Default::default()
        }],
        ..Default::default()
    }
}

/// A type whose JSON Schema has no protobuf form, or a recorded schema that does not decode.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SchemaError(String);

impl From<String> for SchemaError {
    fn from(s: String) -> Self {
        SchemaError(s)
    }
}

impl From<&str> for SchemaError {
    fn from(s: &str) -> Self {
        SchemaError(s.to_string())
    }
}

/// A message that does not fit its schema (a programming error: the schema is the type's own).
#[derive(Debug)]
pub struct ProtoError(String);

impl std::fmt::Display for ProtoError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ProtoError {}

impl serde::ser::Error for ProtoError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        ProtoError(msg.to_string())
    }
}

mod encoder;
use encoder::{At, Encoder};

pub use report_format::Decoder;

#[cfg(test)]
mod tests;
