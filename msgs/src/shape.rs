//! Test-only: a serde serializer that records the shape of a value (field names, order and kinds),
//! so every struct can be compared with its `.msg` file without trusting either side.

use serde::ser::{self, Impossible, Serialize};
use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Prim(&'static str),
    Seq(Box<Shape>),
    Fixed(usize, Box<Shape>),
    Struct(&'static str, Vec<(&'static str, Shape)>),
}

#[derive(Debug)]
pub struct ShapeError(String);
impl fmt::Display for ShapeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for ShapeError {}
impl ser::Error for ShapeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        ShapeError(msg.to_string())
    }
}

pub fn shape_of<T: Serialize>(value: &T) -> Shape {
    value.serialize(Recorder).expect("shape recording failed")
}

struct Recorder;

pub struct SeqRec {
    first: Option<Shape>,
    len: usize,
    fixed: bool,
}
pub struct StructRec {
    name: &'static str,
    fields: Vec<(&'static str, Shape)>,
}

macro_rules! prim {
    ($($f:ident: $t:ty => $n:literal),*) => {
        $(fn $f(self, _: $t) -> Result<Shape, ShapeError> { Ok(Shape::Prim($n)) })*
    };
}

impl ser::Serializer for Recorder {
    type Ok = Shape;
    type Error = ShapeError;
    type SerializeSeq = SeqRec;
    type SerializeTuple = SeqRec;
    type SerializeTupleStruct = Impossible<Shape, ShapeError>;
    type SerializeTupleVariant = Impossible<Shape, ShapeError>;
    type SerializeMap = Impossible<Shape, ShapeError>;
    type SerializeStruct = StructRec;
    type SerializeStructVariant = Impossible<Shape, ShapeError>;

    prim!(serialize_bool: bool => "bool", serialize_i8: i8 => "int8", serialize_i16: i16 => "int16",
          serialize_i32: i32 => "int32", serialize_i64: i64 => "int64", serialize_u8: u8 => "uint8",
          serialize_u16: u16 => "uint16", serialize_u32: u32 => "uint32", serialize_u64: u64 => "uint64",
          serialize_f32: f32 => "float32", serialize_f64: f64 => "float64", serialize_char: char => "char",
          serialize_str: &str => "string", serialize_bytes: &[u8] => "bytes");

    fn serialize_none(self) -> Result<Shape, ShapeError> {
        Err(ShapeError("Option has no ROS 2 equivalent".into()))
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<Shape, ShapeError> {
        Err(ShapeError("Option has no ROS 2 equivalent".into()))
    }
    fn serialize_unit(self) -> Result<Shape, ShapeError> {
        Err(ShapeError("unit".into()))
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<Shape, ShapeError> {
        Err(ShapeError("unit struct".into()))
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Result<Shape, ShapeError> {
        Err(ShapeError("enum".into()))
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(self, _: &'static str, v: &T) -> Result<Shape, ShapeError> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<Shape, ShapeError> {
        Err(ShapeError("enum".into()))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<SeqRec, ShapeError> {
        Ok(SeqRec { first: None, len: len.unwrap_or(0), fixed: false })
    }
    fn serialize_tuple(self, len: usize) -> Result<SeqRec, ShapeError> {
        Ok(SeqRec { first: None, len, fixed: true })
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self::SerializeTupleStruct, ShapeError> {
        Err(ShapeError("tuple struct".into()))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, ShapeError> {
        Err(ShapeError("enum".into()))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, ShapeError> {
        Err(ShapeError("map".into()))
    }
    fn serialize_struct(self, name: &'static str, _: usize) -> Result<StructRec, ShapeError> {
        Ok(StructRec { name, fields: Vec::new() })
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, ShapeError> {
        Err(ShapeError("enum".into()))
    }
}

impl SeqRec {
    fn push<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        let s = v.serialize(Recorder)?;
        match &self.first {
            None => self.first = Some(s),
            Some(f) if *f != s => return Err(ShapeError("mixed element shapes".into())),
            Some(_) => {}
        }
        Ok(())
    }
    fn finish(self) -> Result<Shape, ShapeError> {
        let elem = Box::new(self.first.ok_or_else(|| ShapeError("empty sequence: use a sample with elements".into()))?);
        Ok(if self.fixed { Shape::Fixed(self.len, elem) } else { Shape::Seq(elem) })
    }
}

impl ser::SerializeSeq for SeqRec {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        self.push(v)
    }
    fn end(self) -> Result<Shape, ShapeError> {
        self.finish()
    }
}

impl ser::SerializeTuple for SeqRec {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        self.push(v)
    }
    fn end(self) -> Result<Shape, ShapeError> {
        self.finish()
    }
}

impl ser::SerializeStruct for StructRec {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, key: &'static str, v: &T) -> Result<(), ShapeError> {
        self.fields.push((key, v.serialize(Recorder)?));
        Ok(())
    }
    fn end(self) -> Result<Shape, ShapeError> {
        Ok(Shape::Struct(self.name, self.fields))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::definition::{self, ArrayKind};
    use crate::{Message, samples};

    /// The shape a `.msg` definition prescribes, built from the text alone.
    fn shape_from_msg(type_name: &str) -> Vec<(String, Shape)> {
        let text = definition::definition(type_name).unwrap_or_else(|| panic!("no definition for {type_name}"));
        let pkg = type_name.split('/').next().unwrap();
        definition::parse_fields(text)
            .unwrap()
            .into_iter()
            .map(|field| {
                let elem = match field.base_type.as_str() {
                    "byte" => Shape::Prim("uint8"),
                    prim if definition::is_primitive(prim) => Shape::Prim(match prim {
                        "bool" => "bool",
                        "int8" => "int8",
                        "uint8" => "uint8",
                        "int16" => "int16",
                        "uint16" => "uint16",
                        "int32" => "int32",
                        "uint32" => "uint32",
                        "int64" => "int64",
                        "uint64" => "uint64",
                        "float32" => "float32",
                        "float64" => "float64",
                        "string" => "string",
                        other => panic!("unmapped primitive {other}"),
                    }),
                    nested => {
                        let full = definition::qualify(nested, pkg);
                        let short = full.rsplit('/').next().unwrap();
                        let leaked: &'static str = Box::leak(short.to_string().into_boxed_str());
                        let fields = shape_from_msg(&full).into_iter().map(|(n, s)| (&*Box::leak(n.into_boxed_str()), s)).collect();
                        Shape::Struct(leaked, fields)
                    }
                };
                let shape = match field.array {
                    ArrayKind::Scalar => elem,
                    ArrayKind::Fixed(n) => Shape::Fixed(n, Box::new(elem)),
                    ArrayKind::Unbounded | ArrayKind::Bounded(_) => Shape::Seq(Box::new(elem)),
                };
                (field.name, shape)
            })
            .collect()
    }

    fn struct_fields(shape: Shape) -> Vec<(String, Shape)> {
        match shape {
            Shape::Struct(_, fields) => fields.into_iter().map(|(n, s)| (n.to_string(), s)).collect(),
            other => panic!("not a struct: {other:?}"),
        }
    }

    #[test]
    fn every_struct_matches_its_msg_file_field_for_field() {
        let samples = samples::all();
        assert_eq!(samples.len(), Message::TYPE_NAMES.len(), "one sample per routable type");
        for msg in samples {
            let rust = struct_fields(msg.shape());
            let file = shape_from_msg(msg.type_name());
            assert_eq!(rust, file, "{} differs from its .msg file", msg.type_name());
        }
    }

    #[test]
    fn a_mismatch_is_detected() {
        // Guard against a comparison that always passes: a struct with swapped fields must differ.
        #[derive(serde::Serialize)]
        struct Swapped {
            nanosec: u32,
            sec: i32,
        }
        let rust = struct_fields(shape_of(&Swapped { nanosec: 1, sec: 2 }));
        assert_ne!(rust, shape_from_msg("builtin_interfaces/msg/Time"));
    }
}
