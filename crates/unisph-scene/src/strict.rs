//! What a scene file must be before its fields are read: one JSON document, an object at the
//! root, and no key twice in any object. serde_json on its own keeps the last of two equal keys
//! (`"method": "dfsph", "method": "wcsph"` ran WCSPH), reads a struct from an array by position,
//! and stops at the end of the first document, so text after it went unread.

use std::cell::RefCell;
use std::collections::HashSet;
use std::fmt;

use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};

use crate::error::{join, SceneError};

/// Refuse trailing content, a root that is not an object, and duplicate keys, naming the path.
/// Text that is not valid JSON passes: the scene parser reports it with its path.
pub fn check(text: &str) -> Result<(), SceneError> {
    let found = RefCell::new(None);
    let mut de = serde_json::Deserializer::from_str(text);
    let walk = Walk {
        path: String::new(),
        found: &found,
    };
    if walk.deserialize(&mut de).is_err() {
        return found.into_inner().map_or(Ok(()), Err);
    }
    de.end().map_err(|e| {
        SceneError::at(
            "",
            format!(
                "not valid JSON: text after the scene's object at line {} column {} (a scene file holds one JSON object)",
                e.line(),
                e.column()
            ),
        )
    })
}

/// One value at `path`: objects are checked for repeated keys, arrays and objects recursed into.
struct Walk<'a> {
    path: String,
    found: &'a RefCell<Option<SceneError>>,
}

impl Walk<'_> {
    /// Record why the scene is refused and stop the walk.
    fn refuse<E: de::Error>(&self, path: String, message: String) -> E {
        *self.found.borrow_mut() = Some(SceneError::at(path, message));
        E::custom("refused")
    }

    /// At the root only an object is a scene.
    fn leaf<E: de::Error>(self, what: &str) -> Result<(), E> {
        if self.path.is_empty() {
            return Err(self.refuse(
                String::new(),
                format!("invalid type: {what}, expected a scene object (`{{ \"simulation\": …, \"materials\": …, \"objects\": … }}`)"),
            ));
        }
        Ok(())
    }
}

impl<'de> DeserializeSeed<'de> for Walk<'_> {
    type Value = ();

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Walk<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E: de::Error>(self, _: bool) -> Result<(), E> {
        self.leaf("a boolean")
    }

    fn visit_i64<E: de::Error>(self, _: i64) -> Result<(), E> {
        self.leaf("a number")
    }

    fn visit_u64<E: de::Error>(self, _: u64) -> Result<(), E> {
        self.leaf("a number")
    }

    fn visit_f64<E: de::Error>(self, _: f64) -> Result<(), E> {
        self.leaf("a number")
    }

    fn visit_str<E: de::Error>(self, _: &str) -> Result<(), E> {
        self.leaf("a string")
    }

    fn visit_unit<E: de::Error>(self) -> Result<(), E> {
        self.leaf("null")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        if self.path.is_empty() {
            return self.leaf("an array");
        }
        let mut i = 0;
        loop {
            let item = Walk {
                path: format!("{}[{i}]", self.path),
                found: self.found,
            };
            if seq.next_element_seed(item)?.is_none() {
                return Ok(());
            }
            i += 1;
        }
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            let path = join(&self.path, &key);
            if seen.contains(&key) {
                return Err(self.refuse(
                    path,
                    format!("duplicate key `{key}`: a key may appear once in an object"),
                ));
            }
            map.next_value_seed(Walk {
                path,
                found: self.found,
            })?;
            seen.insert(key);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::check;

    fn refused(text: &str) -> (String, String) {
        let e = check(text).expect_err(text);
        (e.path, e.message)
    }

    #[test]
    fn one_object_without_repeated_keys_passes() {
        check(r#"{"a": {"b": [1, {"c": 2}], "d": "x"}, "e": null}"#).unwrap();
        // Equal keys in different objects are not repeats.
        check(r#"{"a": {"k": 1}, "b": {"k": 2}, "c": [{"k": 1}, {"k": 2}]}"#).unwrap();
        // Whitespace after the object is not content.
        check("{\"a\": 1}\n\n  ").unwrap();
        // Invalid JSON is left to the scene parser, which names its path.
        check(r#"{"a": [1, }"#).unwrap();
    }

    #[test]
    fn repeated_keys_are_refused_with_their_path() {
        let (path, msg) =
            refused(r#"{"simulation": {"pressure": {"method": "dfsph", "method": "wcsph"}}}"#);
        assert_eq!(path, "simulation.pressure.method");
        assert!(msg.contains("duplicate key `method`"), "{msg}");
        let (path, _) = refused(r#"{"objects": [{"type": "a"}, {"type": "b", "type": "c"}]}"#);
        assert_eq!(path, "objects[1].type");
        let (path, _) = refused(r#"{"a": 1, "a": 1}"#);
        assert_eq!(path, "a");
    }

    #[test]
    fn text_after_the_object_is_refused() {
        for text in [r#"{"a": 1} x"#, r#"{"a": 1} {}"#, "{\"a\": 1}\n{\"a\": 2}"] {
            let (path, msg) = refused(text);
            assert_eq!(path, "");
            assert!(
                msg.contains("text after the scene's object at line"),
                "{msg}"
            );
        }
    }

    #[test]
    fn a_root_that_is_not_an_object_is_refused() {
        for (text, what) in [
            (r#"[{"simulation": {}}]"#, "an array"),
            ("1000", "a number"),
            (r#""scene""#, "a string"),
            ("null", "null"),
            ("true", "a boolean"),
        ] {
            let (path, msg) = refused(text);
            assert_eq!(path, "");
            assert!(
                msg.starts_with(&format!("invalid type: {what}, expected a scene object")),
                "{msg}"
            );
        }
    }
}
