//! JSON read strictly: a key given twice in one object is an error naming it, where
//! `serde_json::Value` would silently keep the last one. State files, checkpoints and the
//! returns of `tell` are read this way, so an edited file cannot say two things at once.

use serde::de::{Deserialize, Deserializer, Error as _, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};
use std::fmt;

/// Parses `text` as JSON, refusing an object that gives a key twice.
///
/// # Errors
/// serde_json's message (with its line and column) for text that is not JSON, or for a
/// duplicated key, `the key "K" is given twice in one object`.
pub fn parse(text: &str) -> Result<Value, serde_json::Error> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value = Strict::deserialize(&mut de)?.0;
    de.end()?;
    Ok(value)
}

/// An optional JSON value deserialised with the duplicate check: for a `Value` field of a
/// type that is read straight from the text (`#[serde(deserialize_with = ...)]`), where
/// serde_json's own `Value` would keep the last of two equal keys.
///
/// # Errors
/// The deserializer's, or the duplicate key's (as [`parse`] words it).
pub fn optional<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Value>, D::Error> {
    Option::<Strict>::deserialize(d).map(|v| v.map(|Strict(v)| v))
}

/// A JSON value deserialised with the duplicate check.
struct Strict(Value);

impl<'de> Deserialize<'de> for Strict {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(StrictVisitor).map(Strict)
    }
}

struct StrictVisitor;

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
        while let Some(Strict(v)) = seq.next_element()? {
            items.push(v);
        }
        Ok(Value::Array(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut object = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if object.contains_key(&key) {
                return Err(A::Error::custom(format!(
                    "the key {key:?} is given twice in one object"
                )));
            }
            let Strict(v) = map.next_value()?;
            object.insert(key, v);
        }
        Ok(Value::Object(object))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_duplicated_key_is_named_at_any_depth() {
        let e = parse(r#"{"a": 1, "b": {"c": 2, "c": 3}}"#).unwrap_err();
        assert!(
            e.to_string().contains("the key \"c\" is given twice"),
            "{e}"
        );
        assert!(parse(r#"{"a": 1, "a": 1}"#).is_err());
    }

    #[test]
    fn an_optional_field_is_read_strictly() {
        #[derive(serde::Deserialize, Debug)]
        struct Holder {
            #[serde(default, deserialize_with = "optional")]
            value: Option<Value>,
        }
        let read = |t: &str| serde_json::from_str::<Holder>(t);
        assert_eq!(read(r#"{}"#).unwrap().value, None);
        assert_eq!(read(r#"{"value": null}"#).unwrap().value, None);
        assert_eq!(
            read(r#"{"value": {"a": [1]}}"#).unwrap().value,
            Some(serde_json::json!({"a": [1]}))
        );
        let e = read(r#"{"value": {"a": 1, "a": 2}}"#).unwrap_err();
        assert!(
            e.to_string().contains("the key \"a\" is given twice"),
            "{e}"
        );
    }

    #[test]
    fn values_read_as_serde_json_reads_them() {
        let text =
            r#"{"x": [1, -2, 0.1, 1e300, "s", null, true, {"y": []}], "z": 18446744073709551615}"#;
        assert_eq!(
            parse(text).unwrap(),
            serde_json::from_str::<Value>(text).unwrap()
        );
        assert!(parse("[1] 2").is_err(), "trailing text");
    }
}
