//! Binary image bodies: `POST /v1/<family>/<op>` with `Content-Type: image/png` (or
//! `image/jpeg`, `image/x-portable-anymap`, `image/x-pfm`) sends the file itself as the
//! operation's `image` field; every other field comes from the query string, typed by the
//! request's schema (`?sigma=3&padding=reflect`; arrays and objects as JSON text,
//! `?steps=[{"op":"gaussian","sigma":2}]`). The answer is the same JSON, or with `Accept:
//! image/png` the main image itself.
//!
//! Only operations whose body has a required `image` and no other required image field take a
//! binary body ([`BinarySpec::of`]); the others, and any other media type, answer 415.
//!
//! The file is decoded straight from the body bytes: no base64 in and, with `Accept:
//! image/png`, none out.

use std::collections::HashSet;

use serde_json::{Map, Value};

use crate::http::error::ApiError;

/// The media types a binary image body may be declared as (the first four are documented).
pub const IMAGE_MEDIA_TYPES: &[&str] = &[
    "image/png",
    "image/jpeg",
    "image/x-portable-anymap",
    "image/x-pfm",
    "image/x-portable-floatmap",
    "image/x-portable-graymap",
    "image/x-portable-pixmap",
];

/// The documented binary body media types.
pub const DOCUMENTED_MEDIA_TYPES: &[&str] = &[
    "image/png",
    "image/jpeg",
    "image/x-portable-anymap",
    "image/x-pfm",
];

/// The `data` of the `image` object standing for the body's file. It is not base64 (a NUL
/// character), so a JSON body that sends it is refused as bad base64.
pub const BODY_FILE: &str = "\u{0}binary-body";

/// What a binary body needs to know about an operation's request: which query fields are
/// strings (taken verbatim; every other value is read as JSON text when it parses).
#[derive(Debug, Clone, Default)]
pub struct BinarySpec {
    strings: HashSet<String>,
}

const IMAGE_REF: &str = "#/components/schemas/ImageInput";

fn refs_image(v: &Value) -> bool {
    match v {
        Value::Object(m) => {
            m.get("$ref").and_then(Value::as_str) == Some(IMAGE_REF) || m.values().any(refs_image)
        }
        Value::Array(a) => a.iter().any(refs_image),
        _ => false,
    }
}

fn resolve<'a>(v: &'a Value, components: &'a Map<String, Value>, depth: usize) -> &'a Value {
    if depth > 0
        && let Some(name) = v
            .get("$ref")
            .and_then(Value::as_str)
            .and_then(|r| r.strip_prefix("#/components/schemas/"))
        && let Some(t) = components.get(name)
    {
        return resolve(t, components, depth - 1);
    }
    v
}

/// Whether a property's values are strings (enums of names): `type: string`, a string enum, or
/// a `oneOf`/`anyOf` whose non-null branches all are.
fn is_string(v: &Value, components: &Map<String, Value>, depth: usize) -> bool {
    let v = resolve(v, components, 8);
    if depth == 0 {
        return false;
    }
    let is_type = |t: &str| match v.get("type") {
        Some(Value::String(s)) => s == t,
        Some(Value::Array(a)) => a.iter().any(|x| x == t),
        _ => false,
    };
    if is_type("string") && !is_type("number") && !is_type("integer") {
        return true;
    }
    if let Some(Value::Array(e)) = v.get("enum") {
        return !e.is_empty() && e.iter().all(|x| x.is_string() || x.is_null());
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(Value::Array(branches)) = v.get(key) {
            let non_null: Vec<&Value> = branches
                .iter()
                .filter(|b| b.get("type").and_then(Value::as_str) != Some("null"))
                .collect();
            return !non_null.is_empty()
                && non_null.iter().all(|b| is_string(b, components, depth - 1));
        }
    }
    false
}

impl BinarySpec {
    /// The spec of a request schema among `components`, or `None` when the request has no
    /// required `image` field or another required image field (no binary body then).
    pub fn of(request: &Value, components: &Map<String, Value>) -> Option<Self> {
        let request = resolve(request, components, 8);
        let props = request.get("properties")?.as_object()?;
        let required: Vec<&str> = request
            .get("required")
            .and_then(Value::as_array)
            .map(|r| r.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        let image = props.get("image")?;
        if !required.contains(&"image") || !refs_image(image) {
            return None;
        }
        if required
            .iter()
            .any(|r| *r != "image" && props.get(*r).is_some_and(refs_image))
        {
            return None;
        }
        let mut strings: HashSet<String> = props
            .iter()
            .filter(|(k, v)| *k != "image" && is_string(v, components, 8))
            .map(|(k, _)| k.clone())
            .collect();
        strings.insert("encoding".into());
        Some(Self { strings })
    }

    /// The fields given verbatim as strings (every other query value is read as JSON text).
    pub fn string_fields(&self) -> Vec<String> {
        let mut v: Vec<String> = self.strings.iter().cloned().collect();
        v.sort_unstable();
        v
    }

    /// The JSON body of a binary request: the query's fields, typed, and `image` standing for
    /// the body's file ([`BODY_FILE`]).
    pub fn body(&self, query: &str) -> Result<Map<String, Value>, ApiError> {
        let mut map = Map::new();
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            let (k, v) = (decode_component(k)?, decode_component(v)?);
            if k == "image" {
                return Err(ApiError::invalid(
                    "image",
                    "is the body itself with a binary Content-Type, not a query field",
                ));
            }
            let value = if self.strings.contains(&k) {
                Value::String(v)
            } else {
                serde_json::from_str::<Value>(&v).unwrap_or(Value::String(v))
            };
            if map.insert(k.clone(), value).is_some() {
                return Err(ApiError::invalid(&k, "is given more than once"));
            }
        }
        map.insert("image".into(), serde_json::json!({"data": BODY_FILE}));
        Ok(map)
    }
}

/// Percent-decoding of one query component (`+` is a space).
fn decode_component(s: &str) -> Result<String, ApiError> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'+' => out.push(b' '),
            b'%' => {
                let hex = b
                    .get(i + 1..i + 3)
                    .and_then(|h| std::str::from_utf8(h).ok())
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(|| ApiError::bad_request("query", "malformed percent-encoding"))?;
                out.push(hex);
                i += 2;
            }
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8(out).map_err(|_| ApiError::bad_request("query", "not UTF-8"))
}

/// Whether a `Content-Type` essence (lower case, no parameters) is a binary image body.
pub fn is_image_type(essence: &str) -> bool {
    IMAGE_MEDIA_TYPES.contains(&essence)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn components() -> Map<String, Value> {
        json!({
            "ImageInput": {"type": "object"},
            "PadName": {"type": "string", "enum": ["reflect", "zero"]},
        })
        .as_object()
        .unwrap()
        .clone()
    }

    #[test]
    fn spec_types_query_fields_by_schema() {
        let req = json!({
            "type": "object",
            "required": ["image", "sigma"],
            "properties": {
                "image": {"$ref": IMAGE_REF},
                "sigma": {"type": "number"},
                "padding": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/PadName"}]},
                "name": {"type": ["string", "null"]},
                "points": {"type": "array"}
            }
        });
        let spec = BinarySpec::of(&req, &components()).unwrap();
        let body = spec
            .body("sigma=3&padding=reflect&name=12&points=%5B%5B1%2C2%5D%5D&flag=true")
            .unwrap();
        assert_eq!(body["sigma"], json!(3));
        assert_eq!(body["padding"], json!("reflect"));
        assert_eq!(body["name"], json!("12"));
        assert_eq!(body["points"], json!([[1, 2]]));
        assert_eq!(body["flag"], json!(true));
        assert_eq!(body["image"]["data"], json!(BODY_FILE));
        assert!(spec.body("sigma=1&sigma=2").is_err());
        assert!(spec.body("sigma=%zz").is_err());
    }

    #[test]
    fn two_required_images_take_no_binary_body() {
        let req = json!({
            "type": "object",
            "required": ["image", "other"],
            "properties": {"image": {"$ref": IMAGE_REF}, "other": {"$ref": IMAGE_REF}}
        });
        assert!(BinarySpec::of(&req, &components()).is_none());
        let req = json!({"type": "object", "required": ["left"], "properties": {"left": {"$ref": IMAGE_REF}}});
        assert!(BinarySpec::of(&req, &components()).is_none());
    }
}
