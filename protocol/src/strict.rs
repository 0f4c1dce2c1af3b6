//! Strict postcard decoding: a message from exactly its canonical encoding, without
//! encoding it again.
//!
//! postcard encodes each value of a type one way only, except its varints: a varint may
//! be padded with continuation bytes of zero bits (`0x81 0x00` reads as 1), which
//! postcard reads but never writes. This deserialiser reads postcard's format as
//! postcard 1.x does, with two differences, and so accepts exactly the bytes that
//! postcard reads *and* writes again identically (its canonical encoding):
//! - a varint of more than one byte whose last byte is `0x00` (overlong) is refused;
//! - the value must use every byte of the input ([`decode`] checks it).
//!
//! Everything else is postcard's own strictness, kept here: a bool is `0` or `1`; an
//! `Option` tag `0` or `1`; a varint that does not fit its type (too many bytes, or
//! bits past the type's width in its last byte) is refused; an enum's variant index is
//! a `u32` varint that the type's derived `Deserialize` checks against its variants.
//! Floats are their 4 little-endian bytes, any bit pattern (NaNs kept as they are).
//!
//! Only what the wire's types use is implemented: `bool`, `u8`, `u16`, `u32`, `u64`,
//! `f32`, `Option`, fixed-size arrays (tuples), structs, unit structs, newtype structs,
//! and enums with unit, newtype, tuple and struct variants. Anything else (signed
//! integers, `u128`, `f64`, `char`, strings, bytes, sequences, maps) is refused, so a
//! type that came to use one would fail to decode every time, which the protocol's
//! round-trip tests would show at once; it could never be read leniently.
//!
//! Why not postcard and a check: the device used to decode with postcard and then
//! encode the message again to compare, which linked the serialiser of every host
//! message into the firmware only to refuse overlong varints. A `de_flavors::Flavor`
//! cannot do it instead: it sees the bytes, not where a varint ends (a `u8` of `0x80`
//! followed by a `false` looks like an overlong varint).

use serde::de::{self, DeserializeOwned, DeserializeSeed, IntoDeserializer, Visitor};

/// The only error: the bytes are not the canonical encoding of a value of the type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotCanonical;

impl core::fmt::Display for NotCanonical {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("not the canonical postcard encoding of this type")
    }
}

impl de::StdError for NotCanonical {}

impl de::Error for NotCanonical {
    // The message is dropped: formatting it would bring `core::fmt` into a firmware.
    fn custom<T: core::fmt::Display>(_msg: T) -> Self {
        Self
    }
}

type Result<T> = core::result::Result<T, NotCanonical>;

/// The value whose canonical postcard encoding is exactly `bytes`: `Some` exactly when
/// `postcard::take_from_bytes` reads a value using every byte and `postcard::to_slice`
/// of that value gives `bytes` again, and then the same value.
#[must_use]
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Option<T> {
    let mut de = Strict { input: bytes };
    let value = T::deserialize(&mut de).ok()?;
    de.input.is_empty().then_some(value)
}

/// The input not read yet.
struct Strict<'a> {
    input: &'a [u8],
}

impl<'a> Strict<'a> {
    fn pop(&mut self) -> Result<u8> {
        let (&first, rest) = self.input.split_first().ok_or(NotCanonical)?;
        self.input = rest;
        Ok(first)
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N]> {
        let (first, rest) = self.input.split_first_chunk::<N>().ok_or(NotCanonical)?;
        self.input = rest;
        Ok(*first)
    }

    /// A varint of an unsigned type of `BITS` bits (16, 32 or 64): 7 bits a byte, least
    /// significant first, the high bit set on every byte but the last; at most
    /// `BITS.div_ceil(7)` bytes, no bits past `BITS`, and (the one difference from
    /// postcard) no overlong encoding: a last byte of 0 after another byte.
    fn varint<const BITS: u32>(&mut self) -> Result<u64> {
        let mut value = 0u64;
        let mut shift = 0u32;
        loop {
            let byte = self.pop()?;
            let bits = u64::from(byte & 0x7F);
            // Bits past the type's width (this also ends a varint that is too long:
            // past its last byte `shift >= BITS`, where every bit is past it).
            if bits.checked_shr(BITS.saturating_sub(shift)).unwrap_or(0) != 0 || shift >= BITS {
                return Err(NotCanonical);
            }
            value |= bits.wrapping_shl(shift);
            if byte & 0x80 == 0 {
                return if byte == 0 && shift > 0 { Err(NotCanonical) } else { Ok(value) };
            }
            shift += 7;
        }
    }

    fn varint_u32(&mut self) -> Result<u32> {
        u32::try_from(self.varint::<32>()?).map_err(|_| NotCanonical)
    }
}

/// `len` values in a row: the elements of an array, a tuple, or the fields of a struct.
struct Fields<'s, 'a> {
    de: &'s mut Strict<'a>,
    len: usize,
}

impl<'de> de::SeqAccess<'de> for Fields<'_, '_> {
    type Error = NotCanonical;

    fn next_element_seed<S: DeserializeSeed<'de>>(&mut self, seed: S) -> Result<Option<S::Value>> {
        if self.len == 0 {
            return Ok(None);
        }
        self.len -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.len)
    }
}

impl<'de> de::Deserializer<'de> for &mut Strict<'_> {
    type Error = NotCanonical;

    // Everything not named below (postcard's format is not self-describing, and the
    // wire's types use nothing else).
    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(NotCanonical)
    }

    serde::forward_to_deserialize_any! {
        i8 i16 i32 i64 i128 u128 f64 char str string bytes byte_buf seq map identifier ignored_any
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        match self.pop()? {
            0 => visitor.visit_bool(false),
            1 => visitor.visit_bool(true),
            _ => Err(NotCanonical),
        }
    }

    fn deserialize_u8<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_u8(self.pop()?)
    }

    fn deserialize_u16<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_u16(u16::try_from(self.varint::<16>()?).map_err(|_| NotCanonical)?)
    }

    fn deserialize_u32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_u32(self.varint_u32()?)
    }

    fn deserialize_u64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_u64(self.varint::<64>()?)
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_f32(f32::from_le_bytes(self.take::<4>()?))
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        match self.pop()? {
            0 => visitor.visit_none(),
            1 => visitor.visit_some(self),
            _ => Err(NotCanonical),
        }
    }

    // Units take no bytes.
    fn deserialize_unit<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_unit()
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(self, _name: &'static str, visitor: V) -> Result<V::Value> {
        visitor.visit_unit()
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(self, _name: &'static str, visitor: V) -> Result<V::Value> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value> {
        visitor.visit_seq(Fields { de: self, len })
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value> {
        self.deserialize_tuple(len, visitor)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        self.deserialize_tuple(fields.len(), visitor)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        visitor.visit_enum(self)
    }

    fn is_human_readable(&self) -> bool {
        false
    }
}

impl<'de> de::EnumAccess<'de> for &mut Strict<'_> {
    type Error = NotCanonical;
    type Variant = Self;

    // The variant's index, a `u32` varint; the type's `Deserialize` refuses one it does
    // not have.
    fn variant_seed<S: DeserializeSeed<'de>>(self, seed: S) -> Result<(S::Value, Self)> {
        let index = self.varint_u32()?;
        let value = seed.deserialize(IntoDeserializer::<'de, NotCanonical>::into_deserializer(index))?;
        Ok((value, self))
    }
}

impl<'de> de::VariantAccess<'de> for &mut Strict<'_> {
    type Error = NotCanonical;

    fn unit_variant(self) -> Result<()> {
        Ok(())
    }

    fn newtype_variant_seed<S: DeserializeSeed<'de>>(self, seed: S) -> Result<S::Value> {
        seed.deserialize(self)
    }

    fn tuple_variant<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value> {
        de::Deserializer::deserialize_tuple(self, len, visitor)
    }

    fn struct_variant<V: Visitor<'de>>(self, fields: &'static [&'static str], visitor: V) -> Result<V::Value> {
        de::Deserializer::deserialize_tuple(self, fields.len(), visitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every varint of up to 3 bytes and some longer ones, for each width: the strict
    /// reading is postcard's exactly when postcard writes the value back identically.
    #[test]
    fn varints_are_postcards_canonical_ones() {
        fn check<T>(bytes: &[u8])
        where
            T: DeserializeOwned + serde::Serialize + PartialEq + core::fmt::Debug,
        {
            let ours = decode::<T>(bytes);
            let theirs = match postcard::take_from_bytes::<T>(bytes) {
                Ok((v, [])) => (postcard::to_slice(&v, &mut [0u8; 16]).unwrap() == bytes).then_some(v),
                _ => None,
            };
            assert_eq!(ours, theirs, "{bytes:02x?}");
        }
        let interesting = [0x00, 0x01, 0x02, 0x03, 0x04, 0x0F, 0x10, 0x1F, 0x7F, 0x80, 0x81, 0xFE, 0xFF];
        for a in 0..=255u8 {
            check::<u16>(&[a]);
            check::<u32>(&[a]);
            check::<u64>(&[a]);
            for b in 0..=255u8 {
                check::<u16>(&[a, b]);
                check::<u32>(&[a, b]);
                check::<u64>(&[a, b]);
                for c in interesting {
                    check::<u16>(&[a, b, c]);
                    check::<u32>(&[a, b, c]);
                }
            }
        }
        for n in 3..=11 {
            for last in interesting {
                for fill in [0x80, 0xFF] {
                    let mut bytes = vec![fill; n];
                    bytes[n - 1] = last;
                    check::<u16>(&bytes);
                    check::<u32>(&bytes);
                    check::<u64>(&bytes);
                }
            }
        }
        assert_eq!(decode::<u64>(&[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x01]), Some(u64::MAX));
        assert_eq!(decode::<u32>(&[0x81, 0x00]), None);
        assert_eq!(decode::<u32>(&[0x01, 0x00]), None);
    }
}
