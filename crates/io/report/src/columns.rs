//! A CSV file's columns, derived from its row type: the row's fields in declaration order, an
//! array field `q` of n elements as the columns `q1` … `qn`. So a row type is written once,
//! with the loop's own arrays, and its header follows from it: an arm with more joints gets
//! more columns without a line changed here, and the reader refuses a file whose header is not
//! the one its row type makes.
//!
//! The rows themselves go through the `csv` crate without headers, which flattens arrays into
//! consecutive fields and reads them back positionally; only the header needs the names.

use serde::ser::{self, Impossible, Serialize};

/// Why a row type has no columns: it is not a struct of scalars and arrays of scalars.
#[derive(Debug, thiserror::Error)]
#[error("a CSV row must be a struct of numbers, strings and arrays of them: {0}")]
pub struct ColumnsError(String);

impl ser::Error for ColumnsError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

/// The columns of `row`'s type, in order.
pub fn columns<R: Serialize>(row: &R) -> Result<Vec<String>, ColumnsError> {
    let mut names = Vec::new();
    row.serialize(Row(&mut names))?;
    Ok(names)
}

/// The header line of `row`'s type: its columns joined by commas, with the newline.
pub fn header_line<R: Serialize>(row: &R) -> Result<String, ColumnsError> {
    Ok(columns(row)?.join(",") + "\n")
}

/// The row: a struct, whose fields name the columns.
struct Row<'a>(&'a mut Vec<String>);

/// One field `name`: a scalar is one column, an array one column per element.
struct Field<'a> {
    names: &'a mut Vec<String>,
    name: &'static str,
}

/// The elements of array field `name`, numbered from 1.
struct Elements<'a> {
    names: &'a mut Vec<String>,
    name: &'static str,
    count: usize,
}

fn unsupported<T>(what: &str) -> Result<T, ColumnsError> {
    Err(ColumnsError(format!("{what} is not a column")))
}

/// The `serialize_*` methods of the scalars, each calling `$scalar` on the serializer.
macro_rules! scalars {
    ($scalar:ident) => {
        fn serialize_bool(self, _: bool) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_i8(self, _: i8) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_i16(self, _: i16) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_i32(self, _: i32) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_i64(self, _: i64) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_u8(self, _: u8) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_u16(self, _: u16) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_u32(self, _: u32) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_u64(self, _: u64) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_f32(self, _: f32) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_f64(self, _: f64) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_char(self, _: char) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_str(self, _: &str) -> Result<(), ColumnsError> {
            self.$scalar()
        }
        fn serialize_unit_variant(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
        ) -> Result<(), ColumnsError> {
            self.$scalar()
        }
    };
}

/// The `serialize_*` methods no column shape has.
macro_rules! refused {
    () => {
        fn serialize_bytes(self, _: &[u8]) -> Result<(), ColumnsError> {
            unsupported("a byte string")
        }
        fn serialize_none(self) -> Result<(), ColumnsError> {
            unsupported("an Option")
        }
        fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<(), ColumnsError> {
            unsupported("an Option")
        }
        fn serialize_unit(self) -> Result<(), ColumnsError> {
            unsupported("()")
        }
        fn serialize_unit_struct(self, name: &'static str) -> Result<(), ColumnsError> {
            unsupported(name)
        }
        fn serialize_newtype_struct<T: ?Sized + Serialize>(
            self,
            name: &'static str,
            _: &T,
        ) -> Result<(), ColumnsError> {
            unsupported(name)
        }
        fn serialize_newtype_variant<T: ?Sized + Serialize>(
            self,
            name: &'static str,
            _: u32,
            _: &'static str,
            _: &T,
        ) -> Result<(), ColumnsError> {
            unsupported(name)
        }
        fn serialize_tuple_struct(
            self,
            name: &'static str,
            _: usize,
        ) -> Result<Self::SerializeTupleStruct, ColumnsError> {
            unsupported(name)
        }
        fn serialize_tuple_variant(
            self,
            name: &'static str,
            _: u32,
            _: &'static str,
            _: usize,
        ) -> Result<Self::SerializeTupleVariant, ColumnsError> {
            unsupported(name)
        }
        fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, ColumnsError> {
            unsupported("a map")
        }
        fn serialize_struct_variant(
            self,
            name: &'static str,
            _: u32,
            _: &'static str,
            _: usize,
        ) -> Result<Self::SerializeStructVariant, ColumnsError> {
            unsupported(name)
        }
    };
}

impl<'a> ser::Serializer for Row<'a> {
    type Ok = ();
    type Error = ColumnsError;
    type SerializeSeq = Impossible<(), ColumnsError>;
    type SerializeTuple = Impossible<(), ColumnsError>;
    type SerializeTupleStruct = Impossible<(), ColumnsError>;
    type SerializeTupleVariant = Impossible<(), ColumnsError>;
    type SerializeMap = Impossible<(), ColumnsError>;
    type SerializeStruct = Self;
    type SerializeStructVariant = Impossible<(), ColumnsError>;

    scalars!(scalar);
    refused!();

    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, ColumnsError> {
        unsupported("a bare sequence")
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, ColumnsError> {
        unsupported("a bare tuple")
    }
    fn serialize_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStruct, ColumnsError> {
        Ok(self)
    }
}

impl Row<'_> {
    fn scalar(self) -> Result<(), ColumnsError> {
        unsupported("a bare scalar (not a struct)")
    }
}

impl ser::SerializeStruct for Row<'_> {
    type Ok = ();
    type Error = ColumnsError;

    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        name: &'static str,
        value: &T,
    ) -> Result<(), ColumnsError> {
        value.serialize(Field {
            names: self.0,
            name,
        })
    }

    fn end(self) -> Result<(), ColumnsError> {
        Ok(())
    }
}

impl<'a> ser::Serializer for Field<'a> {
    type Ok = ();
    type Error = ColumnsError;
    type SerializeSeq = Elements<'a>;
    type SerializeTuple = Elements<'a>;
    type SerializeTupleStruct = Impossible<(), ColumnsError>;
    type SerializeTupleVariant = Impossible<(), ColumnsError>;
    type SerializeMap = Impossible<(), ColumnsError>;
    type SerializeStruct = Impossible<(), ColumnsError>;
    type SerializeStructVariant = Impossible<(), ColumnsError>;

    scalars!(scalar);
    refused!();

    fn serialize_seq(self, _: Option<usize>) -> Result<Elements<'a>, ColumnsError> {
        Ok(self.elements())
    }
    fn serialize_tuple(self, _: usize) -> Result<Elements<'a>, ColumnsError> {
        Ok(self.elements())
    }
    fn serialize_struct(
        self,
        name: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStruct, ColumnsError> {
        unsupported(&format!("a nested struct ({name} in field {})", self.name))
    }
}

impl<'a> Field<'a> {
    fn scalar(self) -> Result<(), ColumnsError> {
        self.names.push(self.name.to_owned());
        Ok(())
    }

    fn elements(self) -> Elements<'a> {
        Elements {
            names: self.names,
            name: self.name,
            count: 0,
        }
    }
}

impl Elements<'_> {
    fn element(&mut self) -> Result<(), ColumnsError> {
        self.count += 1;
        self.names.push(format!("{}{}", self.name, self.count));
        Ok(())
    }
}

/// A sequence and a tuple (an array) name their elements alike.
macro_rules! elements {
    ($($compound:ident),*) => {$(
        impl ser::$compound for Elements<'_> {
            type Ok = ();
            type Error = ColumnsError;

            fn serialize_element<T: ?Sized + Serialize>(
                &mut self,
                _: &T,
            ) -> Result<(), ColumnsError> {
                self.element()
            }

            fn end(self) -> Result<(), ColumnsError> {
                Ok(())
            }
        }
    )*};
}

elements!(SerializeSeq, SerializeTuple);

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[derive(Serialize)]
    struct Sample {
        seq: u64,
        q: [f64; 2],
        theta_hat: [f64; 3],
        name: &'static str,
        saturated: u32,
    }

    #[test]
    fn a_struct_names_its_scalars_and_numbers_its_array_elements_from_one() {
        let s = Sample {
            seq: 1,
            q: [0.0; 2],
            theta_hat: [0.0; 3],
            name: "x",
            saturated: 0,
        };
        assert_eq!(
            header_line(&s).unwrap(),
            "seq,q1,q2,theta_hat1,theta_hat2,theta_hat3,name,saturated\n"
        );
    }

    #[test]
    fn what_has_no_column_is_refused_naming_it() {
        #[derive(Serialize)]
        struct Nested {
            inner: Inner,
        }
        #[derive(Serialize)]
        struct Inner {
            x: f64,
        }
        let err = columns(&Nested {
            inner: Inner { x: 1.0 },
        })
        .unwrap_err();
        assert!(err.to_string().contains("Inner in field inner"), "{err}");
        let err = columns(&[1.0, 2.0]).unwrap_err();
        assert!(err.to_string().contains("bare tuple"), "{err}");
        #[derive(Serialize)]
        struct Maybe {
            x: Option<f64>,
        }
        let err = columns(&Maybe { x: None }).unwrap_err();
        assert!(err.to_string().contains("Option"), "{err}");
    }
}
