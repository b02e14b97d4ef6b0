//! Reads a recording's channels back: protobuf through the descriptor the recording carries, JSON as it
//! is.

use serde_json::Value;

/// A recorded schema that does not decode.
#[derive(Debug, thiserror::Error)]
#[error("schema {name}: {why}")]
pub struct DecodeError {
    pub name: String,
    pub why: String,
}

/// Reads a recorded channel's messages back as JSON: protobuf through its descriptor (field names
/// as recorded, enums by name, 64-bit integers as numbers, an absent optional as no field), JSON as
/// it is.
pub struct Decoder(Option<prost_reflect::MessageDescriptor>);

impl Decoder {
    /// The decoder of a channel whose schema is `name`, in `encoding`, with `data`.
    pub fn new(name: &str, encoding: &str, data: &[u8]) -> Result<Decoder, DecodeError> {
        match encoding {
            "protobuf" => {
                let err = |why: String| DecodeError {
                    name: name.to_string(),
                    why,
                };
                let pool =
                    prost_reflect::DescriptorPool::decode(data).map_err(|e| err(e.to_string()))?;
                let desc = (pool.get_message_by_name(name))
                    .ok_or_else(|| err("not in its descriptor set".into()))?;
                Ok(Decoder(Some(desc)))
            }
            _ => Ok(Decoder(None)),
        }
    }

    /// The decoder of a recorded MCAP channel (no schema: JSON).
    pub fn for_channel(ch: &mcap::Channel) -> Result<Decoder, DecodeError> {
        match &ch.schema {
            Some(s) => Decoder::new(&s.name, &s.encoding, &s.data),
            None => Ok(Decoder(None)),
        }
    }

    /// One protobuf message, for reading its fields directly (None: a JSON channel, or it does not
    /// decode): what a replay reads, faster than through JSON.
    pub fn message(&self, data: &[u8]) -> Option<prost_reflect::DynamicMessage> {
        prost_reflect::DynamicMessage::decode(self.0.as_ref()?.clone(), data).ok()
    }

    /// One message as JSON (None: it does not decode).
    pub fn decode(&self, data: &[u8]) -> Option<Value> {
        let Some(desc) = &self.0 else {
            return serde_json::from_slice(data).ok();
        };
        let msg = prost_reflect::DynamicMessage::decode(desc.clone(), data).ok()?;
        let options = prost_reflect::SerializeOptions::new()
            .use_proto_field_name(true)
            .stringify_64_bit_integers(false)
            .skip_default_fields(false);
        msg.serialize_with_options(serde_json::value::Serializer, &options)
            .ok()
    }
}
