//! Writes a value in the byte format `arbitrary` (1.x) reads it from, so the seed generator
//! can build structured seeds as typed values: [`to_bytes`]`(&input)` gives the bytes that
//! `Input::arbitrary_take_rest` turns back into `input`.
//!
//! The format (arbitrary 1.5, `derive_arbitrary` 1.5), all front to back:
//! integers little-endian in their width, `bool` one byte (bit 0), `f32` its bits as `u32`,
//! `Option` a `bool` then the value, arrays, tuples and struct fields in order, `Box<T>` as
//! `T`, `Vec<T>` each element preceded by a `true` byte and closed by a `false` byte (also
//! as the last field of the input: `arbitrary_take_rest` stops at `false` or at the end), an
//! enum variant `v` of `n` a `u32` `x` with `(x · n) >> 32 = v`, then its fields.
//!
//! serde does not tell a serializer how many variants an enum has, so [`to_bytes`] takes a
//! table of `(enum name, variant count)`. [`check`] decodes the bytes with `arbitrary` and
//! compares the `Debug` forms, so a wrong table, a format change in a newer `arbitrary`,
//! or a type serde writes differently (a map, a `String`) fails the generator instead of
//! writing seeds that decode to something else.

use std::fmt;

use serde::ser::{self, Serialize};

/// Why a value could not be written.
#[derive(Debug)]
pub struct Error(String);

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Error {}

impl ser::Error for Error {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        Error(msg.to_string())
    }
}

struct Writer<'a> {
    out: Vec<u8>,
    enums: &'a [(&'static str, u32)],
}

impl Writer<'_> {
    fn tag(&mut self, name: &'static str, index: u32) -> Result<(), Error> {
        let n = self
            .enums
            .iter()
            .find(|(e, _)| *e == name)
            .map(|&(_, n)| n)
            .ok_or_else(|| Error(format!("variant count of enum `{name}` not given")))?;
        if index >= n {
            return Err(Error(format!("{name}: variant {index} of {n}")));
        }
        // The smallest x with (x * n) >> 32 == index.
        let x = ((u64::from(index) << 32).div_ceil(u64::from(n))) as u32;
        self.out.extend_from_slice(&x.to_le_bytes());
        Ok(())
    }
}

/// The bytes from which `arbitrary` builds `value` (see the module doc); `enums` names every
/// enum type in it with its number of variants.
///
/// # Errors
/// An enum missing from `enums`, or a type the format has no place for (maps, strings).
pub fn to_bytes<T: Serialize>(value: &T, enums: &[(&'static str, u32)]) -> Result<Vec<u8>, Error> {
    let mut w = Writer {
        out: Vec::new(),
        enums,
    };
    value.serialize(&mut w)?;
    Ok(w.out)
}

/// Panics unless `bytes` decode (with `arbitrary_take_rest`, as `fuzz_target!` does) to a
/// value whose `Debug` form is `value`'s.
pub fn check<T>(value: &T, bytes: &[u8])
where
    T: for<'a> arbitrary::Arbitrary<'a> + fmt::Debug,
{
    let back =
        T::arbitrary_take_rest(arbitrary::Unstructured::new(bytes)).expect("seed bytes decode");
    assert_eq!(
        format!("{back:?}"),
        format!("{value:?}"),
        "seed bytes decode to another value"
    );
}

macro_rules! le {
    ($($f:ident: $t:ty),*) => {
        $(fn $f(self, v: $t) -> Result<(), Error> {
            self.out.extend_from_slice(&v.to_le_bytes());
            Ok(())
        })*
    };
}

impl<'w, 'e> ser::Serializer for &'w mut Writer<'e> {
    type Ok = ();
    type Error = Error;
    type SerializeSeq = Seq<'w, 'e>;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Self;
    type SerializeMap = ser::Impossible<(), Error>;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;

    fn serialize_bool(self, v: bool) -> Result<(), Error> {
        self.out.push(u8::from(v));
        Ok(())
    }
    le!(serialize_i8: i8, serialize_i16: i16, serialize_i32: i32, serialize_i64: i64,
        serialize_u8: u8, serialize_u16: u16, serialize_u32: u32, serialize_u64: u64);
    fn serialize_f32(self, v: f32) -> Result<(), Error> {
        self.serialize_u32(v.to_bits())
    }
    fn serialize_f64(self, v: f64) -> Result<(), Error> {
        self.serialize_u64(v.to_bits())
    }
    fn serialize_char(self, _: char) -> Result<(), Error> {
        Err(Error("char".into()))
    }
    fn serialize_str(self, _: &str) -> Result<(), Error> {
        Err(Error("strings have no place in the format".into()))
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), Error> {
        for &b in v {
            self.out.extend_from_slice(&[1, b]);
        }
        self.out.push(0);
        Ok(())
    }
    fn serialize_none(self) -> Result<(), Error> {
        self.out.push(0);
        Ok(())
    }
    fn serialize_some<T: ?Sized + Serialize>(self, v: &T) -> Result<(), Error> {
        self.out.push(1);
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), Error> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), Error> {
        Ok(())
    }
    fn serialize_unit_variant(
        self,
        name: &'static str,
        i: u32,
        _: &'static str,
    ) -> Result<(), Error> {
        self.tag(name, i)
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<(), Error> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        name: &'static str,
        i: u32,
        _: &'static str,
        v: &T,
    ) -> Result<(), Error> {
        self.tag(name, i)?;
        v.serialize(self)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Seq<'w, 'e>, Error> {
        Ok(Seq(self))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self, Error> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, Error> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        name: &'static str,
        i: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, Error> {
        self.tag(name, i)?;
        Ok(self)
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, Error> {
        Err(Error("maps have no place in the format".into()))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, Error> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        name: &'static str,
        i: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, Error> {
        self.tag(name, i)?;
        Ok(self)
    }
}

/// A `Vec`: each element after a `true` byte, a `false` byte at the end.
pub struct Seq<'w, 'e>(&'w mut Writer<'e>);

impl ser::SerializeSeq for Seq<'_, '_> {
    type Ok = ();
    type Error = Error;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), Error> {
        self.0.out.push(1);
        v.serialize(&mut *self.0)
    }
    fn end(self) -> Result<(), Error> {
        self.0.out.push(0);
        Ok(())
    }
}

macro_rules! in_order {
    ($($tr:ident :: $f:ident),*) => {
        $(impl ser::$tr for &mut Writer<'_> {
            type Ok = ();
            type Error = Error;
            fn $f<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), Error> {
                v.serialize(&mut **self)
            }
            fn end(self) -> Result<(), Error> {
                Ok(())
            }
        })*
    };
}

in_order!(
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field
);

impl ser::SerializeStruct for &mut Writer<'_> {
    type Ok = ();
    type Error = Error;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        _: &'static str,
        v: &T,
    ) -> Result<(), Error> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), Error> {
        Ok(())
    }
}

impl ser::SerializeStructVariant for &mut Writer<'_> {
    type Ok = ();
    type Error = Error;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        _: &'static str,
        v: &T,
    ) -> Result<(), Error> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), Error> {
        Ok(())
    }
}
