//! The serde serializer that writes a recorded message in protobuf's wire format, field by field
//! as its `Serialize` gives them (proto3: a scalar at its default is left out unless it has
//! presence; repeated scalars packed).

use super::{Field, Kind, ProtoError, ProtoSchema, WireType, encode_key, encode_varint};
use serde::ser::{Impossible, Serialize, SerializeSeq, SerializeStruct, SerializeTuple};

/// Where the serializer is in the message.
#[derive(Clone, Copy)]
pub(super) enum At<'a> {
    /// The message itself (a struct).
    Message,
    /// A field's value.
    Field(&'a Field),
    /// A present optional's value (written even at its default).
    Present(&'a Field),
    /// An element of a packed repeated field, written bare.
    Element(&'a Kind),
}

pub(super) struct Encoder<'a> {
    pub(super) schema: &'a ProtoSchema,
    pub(super) at: At<'a>,
    pub(super) out: &'a mut Vec<u8>,
}

/// A scalar as serde hands it over.
#[derive(Clone, Copy)]
enum Scalar<'s> {
    F64(f64),
    U64(u64),
    Bool(bool),
    Name(&'s str),
}

impl<'a> Encoder<'a> {
    fn unexpected(&self, what: &str) -> ProtoError {
        let at = match self.at {
            At::Message => "the message".to_string(),
            At::Field(f) | At::Present(f) => format!("field {}", f.name),
            At::Element(_) => "an element".to_string(),
        };
        ProtoError(format!("{}: {what} at {at}", self.schema.name))
    }

    /// `v` as the number its kind is written as, and its wire type.
    fn number(&self, kind: &Kind, v: Scalar) -> Result<(u64, WireType), ProtoError> {
        Ok(match (kind, v) {
            (Kind::Double, Scalar::F64(x)) => (x.to_bits(), WireType::SixtyFourBit),
            (Kind::Uint64 | Kind::Uint32, Scalar::U64(x)) => (x, WireType::Varint),
            (Kind::Bool, Scalar::Bool(b)) => (b as u64, WireType::Varint),
            (Kind::Enum(names), Scalar::Name(n)) => match names.iter().position(|m| m == n) {
                Some(i) => (i as u64, WireType::Varint),
                None => return Err(self.unexpected(&format!("enum name {n:?}"))),
            },
            _ => return Err(self.unexpected("a value of another type")),
        })
    }

    fn put(self, v: Scalar) -> Result<(), ProtoError> {
        let (kind, field, present) = match self.at {
            At::Field(f) => (&f.kind, Some(f), false),
            At::Present(f) => (&f.kind, Some(f), true),
            At::Element(k) => (k, None, true),
            At::Message => return Err(self.unexpected("a scalar")),
        };
        let (n, wire) = self.number(kind, v)?;
        let write = |out: &mut Vec<u8>| match wire {
            WireType::SixtyFourBit => out.extend_from_slice(&n.to_le_bytes()),
            _ => encode_varint(n, out),
        };
        match field {
            None => write(self.out),
            Some(f) => {
                if f.repeated {
                    return Err(self.unexpected("a scalar for a repeated field"));
                }
                if n != 0 || present {
                    encode_key(f.number, wire, self.out);
                    write(self.out);
                }
            }
        }
        Ok(())
    }

    fn compound(self, what: &str) -> Result<Compound<'a>, ProtoError> {
        let packing = match self.at {
            At::Message => None,
            At::Field(f) if f.repeated => {
                let key_at = self.out.len();
                encode_key(f.number, WireType::LengthDelimited, self.out);
                // The length, one byte until the elements are known to need more.
                self.out.push(0);
                Some((f, key_at, self.out.len() - 1))
            }
            _ => return Err(self.unexpected(what)),
        };
        Ok(Compound {
            schema: self.schema,
            packing,
            out: self.out,
            fields: 0,
        })
    }
}

/// A struct (the message) or a packed repeated field (a tuple or a sequence).
pub(super) struct Compound<'a> {
    schema: &'a ProtoSchema,
    /// None: the message; Some: the repeated field being packed, and where its key and its
    /// length are in `out`.
    packing: Option<(&'a Field, usize, usize)>,
    out: &'a mut Vec<u8>,
    /// How many fields of the message were serialized so far.
    fields: usize,
}

impl Compound<'_> {
    fn element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ProtoError> {
        let Some((f, ..)) = self.packing else {
            return Err(ProtoError(format!(
                "{}: an element outside a field",
                self.schema.name
            )));
        };
        v.serialize(Encoder {
            schema: self.schema,
            at: At::Element(&f.kind),
            out: self.out,
        })
    }

    /// Writes a packed field's length (an empty one is left out).
    fn finish(self) -> Result<(), ProtoError> {
        let Some((_, key_at, len_at)) = self.packing else {
            return Ok(());
        };
        let len = self.out.len() - len_at - 1;
        if len == 0 {
            self.out.truncate(key_at);
        } else if len < 0x80 {
            self.out[len_at] = len as u8;
        } else {
            let mut varint = Vec::with_capacity(10);
            encode_varint(len as u64, &mut varint);
            self.out.splice(len_at..len_at + 1, varint);
        }
        Ok(())
    }
}

impl SerializeStruct for Compound<'_> {
    type Ok = ();
    type Error = ProtoError;

    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), ProtoError> {
        let f = self.schema.field(self.fields, key)?;
        self.fields += 1;
        value.serialize(Encoder {
            schema: self.schema,
            at: At::Field(f),
            out: self.out,
        })
    }

    fn skip_field(&mut self, _key: &'static str) -> Result<(), ProtoError> {
        Ok(())
    }

    fn end(self) -> Result<(), ProtoError> {
        self.finish()
    }
}

impl SerializeTuple for Compound<'_> {
    type Ok = ();
    type Error = ProtoError;

    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ProtoError> {
        self.element(v)
    }

    fn end(self) -> Result<(), ProtoError> {
        self.finish()
    }
}

impl SerializeSeq for Compound<'_> {
    type Ok = ();
    type Error = ProtoError;

    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ProtoError> {
        self.element(v)
    }

    fn end(self) -> Result<(), ProtoError> {
        self.finish()
    }
}

/// The serializer's methods for what a recorded message never holds.
macro_rules! unsupported {
    ($($name:ident($($t:ty),*) -> $ok:ty;)*) => {$(
        fn $name(self, $(_: $t),*) -> Result<$ok, ProtoError> {
            Err(self.unexpected(stringify!($name)))
        }
    )*};
}

impl<'a> serde::Serializer for Encoder<'a> {
    type Ok = ();
    type Error = ProtoError;
    type SerializeSeq = Compound<'a>;
    type SerializeTuple = Compound<'a>;
    type SerializeTupleStruct = Impossible<(), ProtoError>;
    type SerializeTupleVariant = Impossible<(), ProtoError>;
    type SerializeMap = Impossible<(), ProtoError>;
    type SerializeStruct = Compound<'a>;
    type SerializeStructVariant = Impossible<(), ProtoError>;

    fn serialize_f64(self, v: f64) -> Result<(), ProtoError> {
        self.put(Scalar::F64(v))
    }
    fn serialize_f32(self, v: f32) -> Result<(), ProtoError> {
        self.put(Scalar::F64(v.into()))
    }
    fn serialize_u64(self, v: u64) -> Result<(), ProtoError> {
        self.put(Scalar::U64(v))
    }
    fn serialize_u32(self, v: u32) -> Result<(), ProtoError> {
        self.put(Scalar::U64(v.into()))
    }
    fn serialize_u16(self, v: u16) -> Result<(), ProtoError> {
        self.put(Scalar::U64(v.into()))
    }
    fn serialize_u8(self, v: u8) -> Result<(), ProtoError> {
        self.put(Scalar::U64(v.into()))
    }
    fn serialize_bool(self, v: bool) -> Result<(), ProtoError> {
        self.put(Scalar::Bool(v))
    }
    fn serialize_str(self, v: &str) -> Result<(), ProtoError> {
        self.put(Scalar::Name(v))
    }
    fn serialize_none(self) -> Result<(), ProtoError> {
        match self.at {
            At::Field(f) if f.optional => Ok(()),
            _ => Err(self.unexpected("a none")),
        }
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<(), ProtoError> {
        match self.at {
            At::Field(f) if f.optional => v.serialize(Encoder {
                at: At::Present(f),
                ..self
            }),
            _ => Err(self.unexpected("a some")),
        }
    }
    fn serialize_seq(self, _len: Option<usize>) -> Result<Compound<'a>, ProtoError> {
        self.compound("a sequence")
    }
    fn serialize_tuple(self, _len: usize) -> Result<Compound<'a>, ProtoError> {
        self.compound("a tuple")
    }
    fn serialize_struct(
        self,
        _name: &'static str,
        _len: usize,
    ) -> Result<Compound<'a>, ProtoError> {
        self.compound("a struct")
    }
    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _index: u32,
        variant: &'static str,
    ) -> Result<(), ProtoError> {
        self.put(Scalar::Name(variant))
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        v: &T,
    ) -> Result<(), ProtoError> {
        v.serialize(self)
    }

    unsupported! {
        serialize_i8(i8) -> ();
        serialize_i16(i16) -> ();
        serialize_i32(i32) -> ();
        serialize_i64(i64) -> ();
        serialize_char(char) -> ();
        serialize_bytes(&[u8]) -> ();
        serialize_unit() -> ();
        serialize_unit_struct(&'static str) -> ();
        serialize_map(Option<usize>) -> Impossible<(), ProtoError>;
        serialize_tuple_struct(&'static str, usize) -> Impossible<(), ProtoError>;
        serialize_tuple_variant(&'static str, u32, &'static str, usize) -> Impossible<(), ProtoError>;
        serialize_struct_variant(&'static str, u32, &'static str, usize) -> Impossible<(), ProtoError>;
    }

    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _v: &T,
    ) -> Result<(), ProtoError> {
        Err(self.unexpected("a newtype variant"))
    }
}
