//! How the messages read where they are recorded (protobuf in run.mcap, JSON where the live view or a
//! tool wants it), with JSON Schemas to match (schemars, from the fields' doc comments, which carry
//! the units; each recorded field's protobuf number, `x-protobuf-field`, beside it): enums by name,
//! flags as booleans, "none" as null (never u64::MAX, which is above JavaScript's 2^53), no padding.

use schemars::{Schema, SchemaGenerator, json_schema};
use serde::Serializer;

/// A wire enum (a `u8` on the wire) with a name per variant.
pub trait Named: Copy + 'static {
    /// Every variant's name, in wire order.
    const NAMES: &'static [&'static str];
    fn from_wire(v: u8) -> Option<Self>;
    fn name(self) -> &'static str;
}

/// What an unknown wire value of an enum reads as.
pub const UNKNOWN: &str = "unknown";

/// A wire enum's value by name.
pub(crate) fn by_name<E: Named, S: Serializer>(v: &u8, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(E::from_wire(*v).map_or(UNKNOWN, E::name))
}

/// The schema of [`by_name`]: one of the enum's names.
pub(crate) fn names<E: Named>(_: &mut SchemaGenerator) -> Schema {
    let mut all: Vec<&str> = E::NAMES.to_vec();
    all.push(UNKNOWN);
    json_schema!({ "type": "string", "enum": all })
}

/// A 0/1 flag as a boolean.
pub(crate) fn flag<S: Serializer>(v: &u8, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_bool(*v != 0)
}

/// A seq whose u64::MAX means "none": null then.
pub(crate) fn none_if_max<S: Serializer>(v: &u64, s: S) -> Result<S::Ok, S::Error> {
    if *v == u64::MAX {
        s.serialize_none()
    } else {
        s.serialize_some(v)
    }
}
