//! postcard's format, written into a byte slice without postcard: the same bytes as
//! `postcard::to_slice`, with no panic path.
//!
//! postcard's varint writers index a fixed array in a loop (`out[i]`), and at
//! opt-level "z" the bounds check is kept: the one `panic_bounds_check` of a firmware,
//! whose message formatting (`core::fmt`'s integer `Display`) was then linked for it
//! alone. This writer pushes each byte with a checked `get_mut`, and a full buffer is an
//! error, as it is postcard's (`SerializeBufferFull`).
//!
//! The format, as postcard 1.x writes it: `bool` and `u8`/`i8` one byte; `u16`, `u32`,
//! `u64` a varint (7 bits a byte, least significant first, the high bit set on every byte
//! but the last, minimal); `i16`, `i32`, `i64` the varint of their zigzag; `f32`,
//! `f64` their little-endian bytes; `char` as a `str`; `str` and bytes a varint length,
//! then the bytes; `Option` a `0` or a `1` and the value; units nothing; an enum's
//! variant its index as a `u32` varint, then its fields; structs, tuples and arrays
//! their fields in order; sequences and maps a varint length (which must be known),
//! then their elements. Refused (an error, which postcard does not make): `u128`,
//! `i128` and `collect_str`, which nothing here uses.

use serde::ser::{self, Serialize};

/// The only error: the buffer is full (or a value of a kind this writer refuses).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Full;

impl core::fmt::Display for Full {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("the buffer is too small for the value")
    }
}

impl ser::StdError for Full {}

impl ser::Error for Full {
    // The message is dropped: formatting it would bring `core::fmt` into a firmware.
    fn custom<T: core::fmt::Display>(_msg: T) -> Self {
        Self
    }
}

type Result<T = ()> = core::result::Result<T, Full>;

/// Writes `value` at the start of `buf`; its length, `None` if `buf` is too small.
/// The bytes are `postcard::to_slice(value, buf)`'s.
pub fn to_slice_len<T: Serialize + ?Sized>(value: &T, buf: &mut [u8]) -> Option<usize> {
    let mut w = Writer { buf, len: 0 };
    value.serialize(&mut w).ok()?;
    Some(w.len)
}

/// `buf`, of which the first `len` bytes are written.
struct Writer<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl Writer<'_> {
    fn push(&mut self, byte: u8) -> Result {
        *self.buf.get_mut(self.len).ok_or(Full)? = byte;
        self.len += 1;
        Ok(())
    }

    fn extend(&mut self, bytes: &[u8]) -> Result {
        let end = self.len.checked_add(bytes.len()).ok_or(Full)?;
        self.buf.get_mut(self.len..end).ok_or(Full)?.copy_from_slice(bytes);
        self.len = end;
        Ok(())
    }

    /// A varint of any unsigned width (the bytes do not depend on it).
    fn varint(&mut self, mut value: u64) -> Result {
        while value >= 0x80 {
            self.push(value as u8 | 0x80)?;
            value >>= 7;
        }
        self.push(value as u8)
    }

    fn len_prefix(&mut self, len: usize) -> Result {
        self.varint(u64::try_from(len).map_err(|_| Full)?)
    }
}

/// `n` zigzagged: 0, −1, 1, −2, … as 0, 1, 2, 3, …
fn zigzag(n: i64) -> u64 {
    ((n << 1) ^ (n >> 63)) as u64
}

impl ser::Serializer for &mut Writer<'_> {
    type Ok = ();
    type Error = Full;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Self;
    type SerializeMap = Self;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;

    fn is_human_readable(&self) -> bool {
        false
    }

    fn serialize_bool(self, v: bool) -> Result {
        self.push(u8::from(v))
    }

    fn serialize_i8(self, v: i8) -> Result {
        self.push(v as u8)
    }

    // zigzag of the i16 (or i32) is the zigzag of the same value as an i64.
    fn serialize_i16(self, v: i16) -> Result {
        self.varint(zigzag(i64::from(v)))
    }

    fn serialize_i32(self, v: i32) -> Result {
        self.varint(zigzag(i64::from(v)))
    }

    fn serialize_i64(self, v: i64) -> Result {
        self.varint(zigzag(v))
    }

    fn serialize_u8(self, v: u8) -> Result {
        self.push(v)
    }

    fn serialize_u16(self, v: u16) -> Result {
        self.varint(u64::from(v))
    }

    fn serialize_u32(self, v: u32) -> Result {
        self.varint(u64::from(v))
    }

    fn serialize_u64(self, v: u64) -> Result {
        self.varint(v)
    }

    fn serialize_f32(self, v: f32) -> Result {
        self.extend(&v.to_bits().to_le_bytes())
    }

    fn serialize_f64(self, v: f64) -> Result {
        self.extend(&v.to_bits().to_le_bytes())
    }

    fn serialize_char(self, v: char) -> Result {
        self.serialize_str(v.encode_utf8(&mut [0u8; 4]))
    }

    fn serialize_str(self, v: &str) -> Result {
        self.serialize_bytes(v.as_bytes())
    }

    fn serialize_bytes(self, v: &[u8]) -> Result {
        self.len_prefix(v.len())?;
        self.extend(v)
    }

    fn serialize_none(self) -> Result {
        self.push(0)
    }

    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> Result {
        self.push(1)?;
        value.serialize(self)
    }

    fn serialize_unit(self) -> Result {
        Ok(())
    }

    fn serialize_unit_struct(self, _name: &'static str) -> Result {
        Ok(())
    }

    fn serialize_unit_variant(self, _name: &'static str, index: u32, _variant: &'static str) -> Result {
        self.varint(u64::from(index))
    }

    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _name: &'static str, value: &T) -> Result {
        value.serialize(self)
    }

    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        index: u32,
        _variant: &'static str,
        value: &T,
    ) -> Result {
        self.varint(u64::from(index))?;
        value.serialize(self)
    }

    fn serialize_seq(self, len: Option<usize>) -> Result<Self> {
        self.len_prefix(len.ok_or(Full)?)?;
        Ok(self)
    }

    fn serialize_tuple(self, _len: usize) -> Result<Self> {
        Ok(self)
    }

    fn serialize_tuple_struct(self, _name: &'static str, _len: usize) -> Result<Self> {
        Ok(self)
    }

    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self> {
        self.varint(u64::from(index))?;
        Ok(self)
    }

    fn serialize_map(self, len: Option<usize>) -> Result<Self> {
        self.len_prefix(len.ok_or(Full)?)?;
        Ok(self)
    }

    fn serialize_struct(self, _name: &'static str, _len: usize) -> Result<Self> {
        Ok(self)
    }

    fn serialize_struct_variant(
        self,
        _name: &'static str,
        index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self> {
        self.varint(u64::from(index))?;
        Ok(self)
    }

    fn collect_str<T: core::fmt::Display + ?Sized>(self, _value: &T) -> Result {
        Err(Full)
    }
}

/// The compound values: each element or field in order, nothing around them.
macro_rules! compound {
    ($($trait:ident :: $method:ident $(($key:ty))?),*) => {$(
        impl ser::$trait for &mut Writer<'_> {
            type Ok = ();
            type Error = Full;

            fn $method<T: Serialize + ?Sized>(&mut self, $(_key: $key,)? value: &T) -> Result {
                value.serialize(&mut **self)
            }

            fn end(self) -> Result {
                Ok(())
            }
        }
    )*};
}

compound!(
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field,
    SerializeStruct::serialize_field(&'static str),
    SerializeStructVariant::serialize_field(&'static str)
);

impl ser::SerializeMap for &mut Writer<'_> {
    type Ok = ();
    type Error = Full;

    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result {
        key.serialize(&mut **self)
    }

    fn serialize_value<T: Serialize + ?Sized>(&mut self, value: &T) -> Result {
        value.serialize(&mut **self)
    }

    fn end(self) -> Result {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn same<T: Serialize + ?Sized + core::fmt::Debug>(value: &T) {
        let (mut ours, mut theirs) = ([0u8; 64], [0u8; 64]);
        let n = to_slice_len(value, &mut ours).unwrap();
        let expected = postcard::to_slice(value, &mut theirs).unwrap();
        assert_eq!(&ours[..n], expected, "{value:?}");
        // Every buffer too small is refused, as postcard refuses it.
        for short in 0..n {
            assert_eq!(to_slice_len(value, &mut ours[..short]), None, "{value:?} in {short}");
            assert!(postcard::to_slice(value, &mut theirs[..short]).is_err());
        }
    }

    /// postcard's bytes for every kind of value this writer takes, at every varint
    /// length (the message types are compared in `tests/strict.rs`).
    #[test]
    fn the_bytes_are_postcards() {
        for shift in 0..64 {
            for v in [(1u64 << shift) - 1, 1u64 << shift, (1u64 << shift) + 1] {
                same(&v);
                same(&(v as u32));
                same(&(v as u16));
                same(&(v as i64));
                same(&(v as i32));
                same(&(v as i16));
                same(&(v as i64).wrapping_neg());
                same(&(v as i32).wrapping_neg());
                same(&(v as i16).wrapping_neg());
            }
        }
        for v in [u64::MAX, 0] {
            same(&v);
        }
        same(&[i64::MIN, i64::MAX]);
        same(&(true, false, 7u8, -3i8, 1.5f32, -0.0f64, f32::NAN));
        same(&(Some(3u16), None::<u32>, (), 'é', "path"));
        same(&[[1.0f32, 2.0, 3.0]; 4]);
        same(&[0u8; 8][..]);
    }
}
