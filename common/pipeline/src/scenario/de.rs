//! A parsed TOML table as a serde `Deserializer` whose error keeps what serde knows: which field
//! is missing or unknown (and which ones exist), that a value has the wrong type, which enum
//! variants there are. The scenario's error messages are built from these facts and from the
//! two tables involved (the user's and the [schema](super::schema)), never by reading serde's
//! sentences; `serde_path_to_error` tracks the dotted key.

use std::fmt;

use serde::de::value::{MapDeserializer, SeqDeserializer};
use serde::de::{self, Deserializer, IntoDeserializer, Visitor};
use toml::Value;

/// What went wrong at one key, as serde reported it.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum DeError {
    /// A required field is absent.
    Missing(&'static str),
    /// A field the struct does not have; `expected` are the ones it has.
    Unknown {
        field: String,
        expected: &'static [&'static str],
    },
    /// A value of the wrong type or length; `expected` is what the target type says it
    /// wants (used when the schema has no reference value for the key).
    Type { expected: String },
    /// A value of the right type that the field cannot hold (a negative or too large integer).
    Value { found: String, expected: String },
    /// A string that names no variant of an enum.
    Variant {
        variant: String,
        expected: &'static [&'static str],
    },
    /// Anything else (a type's own check).
    Custom(String),
}

impl fmt::Display for DeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeError::Missing(field) => write!(f, "missing field `{field}`"),
            DeError::Unknown { field, .. } => write!(f, "unknown field `{field}`"),
            DeError::Type { expected } => write!(f, "expected {expected}"),
            DeError::Value { found, expected } => write!(f, "{found} is not {expected}"),
            DeError::Variant { variant, expected } => {
                write!(f, "\"{variant}\" is not one of {}", quoted(expected))
            }
            DeError::Custom(message) => f.write_str(message),
        }
    }
}

impl std::error::Error for DeError {}

/// `"a", "b", "c"`.
pub(super) fn quoted(names: &[&str]) -> String {
    let items: Vec<String> = names.iter().map(|n| format!("\"{n}\"")).collect();
    items.join(", ")
}

impl de::Error for DeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        DeError::Custom(msg.to_string())
    }

    fn invalid_type(_: de::Unexpected<'_>, expected: &dyn de::Expected) -> Self {
        DeError::Type {
            expected: expected.to_string(),
        }
    }

    fn invalid_length(_: usize, expected: &dyn de::Expected) -> Self {
        DeError::Type {
            expected: expected.to_string(),
        }
    }

    fn invalid_value(found: de::Unexpected<'_>, expected: &dyn de::Expected) -> Self {
        DeError::Value {
            found: found.to_string(),
            expected: expected.to_string(),
        }
    }

    fn unknown_variant(variant: &str, expected: &'static [&'static str]) -> Self {
        DeError::Variant {
            variant: variant.to_owned(),
            expected,
        }
    }

    fn unknown_field(field: &str, expected: &'static [&'static str]) -> Self {
        DeError::Unknown {
            field: field.to_owned(),
            expected,
        }
    }

    fn missing_field(field: &'static str) -> Self {
        DeError::Missing(field)
    }
}

/// One TOML value to deserialise from.
#[derive(Clone, Copy)]
pub(super) struct ValueDeserializer<'a>(pub &'a Value);

impl<'de> IntoDeserializer<'de, DeError> for ValueDeserializer<'_> {
    type Deserializer = Self;

    fn into_deserializer(self) -> Self {
        self
    }
}

impl<'de> Deserializer<'de> for ValueDeserializer<'_> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        match self.0 {
            Value::String(s) => visitor.visit_str(s),
            Value::Integer(i) => visitor.visit_i64(*i),
            Value::Float(f) => visitor.visit_f64(*f),
            Value::Boolean(b) => visitor.visit_bool(*b),
            Value::Datetime(d) => visitor.visit_string(d.to_string()),
            Value::Array(items) => {
                // `end` rejects elements the visitor left (a fixed-size array given too many).
                let mut seq = SeqDeserializer::new(items.iter().map(ValueDeserializer));
                let out = visitor.visit_seq(&mut seq)?;
                seq.end()?;
                Ok(out)
            }
            Value::Table(table) => {
                let entries = table
                    .iter()
                    .map(|(k, v)| (k.as_str(), ValueDeserializer(v)));
                let mut map = MapDeserializer::new(entries);
                let out = visitor.visit_map(&mut map)?;
                map.end()?;
                Ok(out)
            }
        }
    }

    /// A key that is present holds a value: `Some`.
    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        visitor.visit_some(self)
    }

    /// Enums of the scenario are written as their variant's name.
    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        match self.0 {
            Value::String(s) => visitor.visit_enum(s.as_str().into_deserializer()),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, DeError> {
        visitor.visit_newtype_struct(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        unit unit_struct seq tuple tuple_struct map struct identifier ignored_any
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Sample {
        count: usize,
        #[serde(default)]
        gain: f64,
        pair: [f64; 2],
        kind: Kind,
        #[serde(default)]
        cpu: Option<usize>,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "lowercase")]
    enum Kind {
        Ring,
        Band,
    }

    fn de(text: &str) -> Result<Sample, (String, DeError)> {
        let value = Value::Table(text.parse().unwrap());
        serde_path_to_error::deserialize(ValueDeserializer(&value))
            .map_err(|e| (e.path().to_string(), e.into_inner()))
    }

    #[test]
    fn values_of_every_kind() {
        let s = de("count = 3\ngain = 2\npair = [1, 2.5]\nkind = \"band\"\ncpu = 1").unwrap();
        assert_eq!(
            s,
            Sample {
                count: 3,
                gain: 2.0,
                pair: [1.0, 2.5],
                kind: Kind::Band,
                cpu: Some(1)
            }
        );
    }

    #[test]
    fn errors_keep_serdes_facts_and_the_path() {
        let base = "count = 3\npair = [1, 2]\nkind = \"ring\"";
        let (path, e) = de("pair = [1, 2]\nkind = \"ring\"").unwrap_err();
        assert_eq!((path.as_str(), e), (".", DeError::Missing("count")));
        let (path, e) = de(&format!("{base}\ncuont = 1")).unwrap_err();
        assert_eq!(path, "cuont");
        assert!(
            matches!(e, DeError::Unknown { ref field, expected } if field == "cuont" && expected.contains(&"count"))
        );
        let (path, e) = de("count = \"many\"\npair = [1, 2]\nkind = \"ring\"").unwrap_err();
        assert_eq!(path, "count");
        assert!(matches!(e, DeError::Type { .. }), "{e:?}");
        let (path, e) = de("count = -3\npair = [1, 2]\nkind = \"ring\"").unwrap_err();
        assert_eq!(path, "count");
        assert!(matches!(e, DeError::Value { .. }), "{e:?}");
        // Too few and too many elements of a fixed-size array.
        for pair in ["[1]", "[1, 2, 3]"] {
            let (path, e) = de(&format!("count = 3\npair = {pair}\nkind = \"ring\"")).unwrap_err();
            assert_eq!(path, "pair", "{pair}");
            assert!(matches!(e, DeError::Type { .. }), "{pair}: {e:?}");
        }
        let (path, e) = de("count = 3\npair = [1, 2]\nkind = \"square\"").unwrap_err();
        assert_eq!(path, "kind");
        assert_eq!(
            e,
            DeError::Variant {
                variant: "square".into(),
                expected: &["ring", "band"]
            }
        );
        assert_eq!(e.to_string(), "\"square\" is not one of \"ring\", \"band\"");
    }
}
