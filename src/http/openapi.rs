//! The OpenAPI 3.1 document, generated from the same registry the router is built from.
//!
//! Schemas of request and response types come from their `utoipa::ToSchema` derives; paths,
//! answers and the shared parts (problem+json errors, `Server-Timing`, `x-request-id`, the
//! top-level `encoding` field every operation accepts) are assembled here. The committed copy
//! lives in `api/openapi.json`; `fovea openapi > api/openapi.json` regenerates it, and a test
//! fails when the two differ.

use serde_json::{Map, Value, json};
use utoipa::{PartialSchema, ToSchema};

use crate::http::codec::{Encoding, ImageInput, ImageOutput};
use crate::http::error::{FieldError, Problem};
use crate::http::limits::ComponentLimits;
use crate::http::{FIXED_ROUTES, OpsList, operations};

fn schema_ref(name: &str) -> Value {
    json!({"$ref": format!("#/components/schemas/{name}")})
}

fn problem_answer(description: &str) -> Value {
    json!({
        "description": description,
        "headers": {"x-request-id": {"$ref": "#/components/headers/RequestId"}},
        "content": {"application/problem+json": {"schema": schema_ref("Problem")}}
    })
}

/// The document as a JSON value.
///
/// Panics when two different schemas claim one component name (a programming error that
/// [`try_document`] reports and a unit test catches).
pub fn document() -> Value {
    let mut doc = try_document().unwrap_or_else(|e| panic!("{e}"));
    set_pixel_limit(&mut doc, crate::http::DEFAULT_MAX_PIXELS);
    doc
}

/// The document, or the first component name that two different schemas claim.
///
/// utoipa names a component after its Rust type: two wire enums both called `MethodName` would
/// otherwise collapse into whichever was registered last, and the document would offer one
/// route's values for another's field.
pub fn try_document() -> Result<Value, String> {
    let mut schemas = Map::new();
    let mut clash = None;
    let mut put = |name: String, schema: Value| match schemas.get(&name) {
        Some(old) if *old != schema => {
            clash.get_or_insert(format!(
                "two different schemas are named {name}: {old} and {schema}"
            ));
        }
        _ => {
            schemas.insert(name, schema);
        }
    };
    put(
        "Problem".into(),
        serde_json::to_value(Problem::schema()).unwrap_or_default(),
    );
    put(
        "FieldError".into(),
        serde_json::to_value(FieldError::schema()).unwrap_or_default(),
    );
    put(
        "ImageInput".into(),
        serde_json::to_value(ImageInput::schema()).unwrap_or_default(),
    );
    put(
        "ImageOutput".into(),
        serde_json::to_value(ImageOutput::schema()).unwrap_or_default(),
    );
    put(
        "Encoding".into(),
        serde_json::to_value(Encoding::schema()).unwrap_or_default(),
    );
    put(
        OpsList::name().into_owned(),
        serde_json::to_value(OpsList::schema()).unwrap_or_default(),
    );
    let mut extra = Vec::new();
    OpsList::schemas(&mut extra);
    for (n, s) in extra {
        put(n, serde_json::to_value(s).unwrap_or_default());
    }

    let mut paths = Map::new();
    for r in FIXED_ROUTES {
        let mut responses = Map::new();
        let content = if r.path == "/v1/ops" {
            json!({"application/json": {"schema": schema_ref("OpsList")}})
        } else if r.media_type == "application/json" {
            json!({"application/json": {"schema": {"type": "object"}}})
        } else {
            json!({r.media_type: {"schema": {"type": "string"}}})
        };
        responses.insert(
            "200".into(),
            json!({"description": r.summary, "content": content}),
        );
        if r.may_503 {
            responses.insert("503".into(), json!({"description": "Draining", "content": {"text/plain": {"schema": {"type": "string"}}}}));
        }
        paths.insert(
            r.path.into(),
            json!({"get": {"summary": r.summary, "operationId": op_id("get", r.path), "responses": responses}}),
        );
    }

    for (name, schema) in crate::http::infer::v2::document_schemas() {
        put(name, schema);
    }
    for (path, item) in crate::http::infer::v2::document_paths() {
        paths.insert(path, item);
    }

    for op in operations() {
        for (name, schema) in &op.schemas {
            let mut v = serde_json::to_value(schema).unwrap_or_default();
            if *name == op.request_name {
                inject_encoding(&mut v);
            }
            put(name.clone(), v);
        }
        let mut ok_content = Map::new();
        ok_content.insert(
            "application/json".into(),
            json!({"schema": schema_ref(&op.response_name)}),
        );
        if op.main_image {
            ok_content.insert(
                "image/png".into(),
                json!({"schema": {"type": "string", "contentMediaType": "image/png"}}),
            );
            ok_content.insert(
                "image/x-portable-floatmap".into(),
                json!({"schema": {"type": "string", "contentMediaType": "image/x-portable-floatmap"}}),
            );
            ok_content.insert(
                crate::http::codec::PNM_MEDIA_TYPE.into(),
                json!({"schema": {"type": "string", "contentMediaType": crate::http::codec::PNM_MEDIA_TYPE}}),
            );
        }
        let description = if op.main_image {
            format!(
                "{}\n\nWith `Accept: image/png` (or `image/x-portable-floatmap`, or `image/x-portable-anymap` for the PNG's samples uncompressed: P5 or P6, maxval 255, or 65535 with `encoding: png16`) the main image is returned as the binary body. A float field asked for as `image/png` comes back as a picture, never as values clamped to [0, 1]: a disparity in the turbo colour map over its valid range, invalid black (with `encoding: png16`, KITTI's d x 256 instead); a flow on the Middlebury colour wheel, normalised by the largest magnitude; normals as (n + 1) / 2 RGB; any other field in viridis over its [min, max], or, when it has both signs, in a cool-warm diverging map centred on 0 (several channels: each min-max normalised). Images in [0, 1] come back as they are.",
                op.description
            )
        } else {
            op.description.to_string()
        };
        let post = json!({
            "summary": op.summary,
            "description": description.trim(),
            "operationId": op_id("post", op.path),
            "tags": [op.path.split('/').nth(2).unwrap_or("v1")],
            // No key needed unless the service was started with --api-keys.
            "security": [{}, {"bearer": []}],
            "requestBody": {
                "required": true,
                "content": {"application/json": {"schema": schema_ref(&op.request_name), "example": op.example}}
            },
            "responses": {
                "200": {
                    "description": "Success",
                    "headers": {
                        "Server-Timing": {"$ref": "#/components/headers/ServerTiming"},
                        "x-request-id": {"$ref": "#/components/headers/RequestId"}
                    },
                    "content": ok_content
                },
                "400": problem_answer("Malformed JSON, bad base64, undecodable or truncated image"),
                "401": problem_answer("The service has API keys and the request sent none or an unknown one (`Authorization: Bearer <key>`)"),
                "408": problem_answer("The body did not arrive within the body read timeout"),
                "413": problem_answer("Body over the size limit, or an image over the pixel limit"),
                "415": problem_answer("A Content-Type other than JSON (application/json or application/*+json; a body without one is read as JSON) or, where the operation takes one, an image file (image/png, image/jpeg, image/x-portable-anymap, image/x-pfm)"),
                "422": problem_answer("Invalid field: unknown field, parameter out of range, mismatched sizes"),
                "429": {
                    "description": "The API key's rate limit is reached",
                    "headers": {"Retry-After": {"schema": {"type": "integer"}, "description": "Seconds"}},
                    "content": {"application/problem+json": {"schema": schema_ref("Problem")}}
                },
                "500": problem_answer("A kernel panicked; the answer names the request id"),
                "503": {
                    "description": "The job queue is full",
                    "headers": {"Retry-After": {"schema": {"type": "integer"}, "description": "Seconds"}},
                    "content": {"application/problem+json": {"schema": schema_ref("Problem")}}
                },
                "504": problem_answer("The job ran past its deadline and was cancelled")
            }
        });
        let mut post = post;
        if !op.path_params.is_empty() {
            post["parameters"] = op
                .path_params
                .iter()
                .map(|p| {
                    json!({"name": p.name, "in": "path", "required": true, "description": p.description,
                           "schema": {"type": "string"}, "example": p.example})
                })
                .collect();
            post["responses"]["404"] = problem_answer("Nothing of that name (the path parameter)");
        }
        paths.insert(op.path.into(), json!({"post": post}));
    }
    if let Some(e) = clash {
        return Err(e);
    }
    for op in operations() {
        for l in &op.limits {
            apply_limits(&mut schemas, l)?;
        }
    }
    for op in operations().iter().filter(|o| o.binary_body) {
        let request = schemas.get(&op.request_name).cloned().unwrap_or_default();
        if let Some(post) = paths.get_mut(op.path).and_then(|p| p.get_mut("post")) {
            add_binary_body(post, &op.request_name, &request, &schemas);
        }
    }

    Ok(json!({
        "openapi": "3.1.0",
        "info": {
            "title": "Fovea",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Computer vision over HTTP/JSON. Images in are `{\"data\": base64 file}` (PNG 8/16-bit, JPEG, PNM, PFM; format sniffed) or `{\"raw\": base64 f32 LE, width, height, channels}`; 8-bit samples become v/255, 16-bit v/65535. Images out are `{width, height, channels, encoding, data}`; every operation takes an optional top-level `encoding` (`png`, `png16`, `pfm`, `raw`). Pixel coordinates: x right, y down, (0, 0) the centre of the top-left pixel. Errors are RFC 9457 problem+json. Every /v1 answer carries `Server-Timing` with queue, decode, kernel and encode milliseconds."
        },
        "paths": paths,
        "components": {
            "securitySchemes": {
                "bearer": {"type": "http", "scheme": "bearer", "description": "An API key from the service's --api-keys file"}
            },
            "schemas": schemas,
            "headers": {
                "ServerTiming": {
                    "description": "Milliseconds per phase: `queue;dur=.., decode;dur=.., kernel;dur=.., encode;dur=..`",
                    "schema": {"type": "string"}
                },
                "RequestId": {
                    "description": "The request id: echoed from the request or generated",
                    "schema": {"type": "string"}
                }
            }
        }
    }))
}

/// Writes `limits` into the properties of component `name` as JSON Schema keywords. A keyword
/// already there with another value means two owners disagree: an error.
fn apply_limits(schemas: &mut Map<String, Value>, limits: &ComponentLimits) -> Result<(), String> {
    let name = &limits.name;
    let schema = schemas
        .get_mut(name.as_ref())
        .ok_or_else(|| format!("limits for {name}, which is not in the document"))?;
    // "Given" means present and not null: the server reads an explicit `null` as absent.
    let given = |fields: &[&str]| {
        let props: Map<String, Value> = fields
            .iter()
            .map(|f| (f.to_string(), json!({"not": {"type": "null"}})))
            .collect();
        json!({"required": fields, "properties": props})
    };
    let mut groups = Vec::new();
    for g in limits.one_of {
        groups.push(json!({"oneOf": g.iter().map(|f| given(&[f])).collect::<Vec<_>>()}));
    }
    for g in limits.at_most_one {
        for (i, a) in g.iter().enumerate() {
            for b in &g[i + 1..] {
                groups.push(json!({"not": given(&[a, b])}));
            }
        }
    }
    if !groups.is_empty() {
        let all = schema
            .as_object_mut()
            .ok_or_else(|| format!("{name}: not a schema object"))?
            .entry("allOf")
            .or_insert_with(|| json!([]));
        for g in groups {
            if let Some(a) = all.as_array_mut()
                && !a.contains(&g)
            {
                a.push(g);
            }
        }
    }
    let props = schema
        .get_mut("properties")
        .and_then(Value::as_object_mut)
        .ok_or_else(|| format!("limits for {name}, which has no object schema"))?;
    for l in limits.fields {
        let prop = props
            .get_mut(l.field)
            .ok_or_else(|| format!("a limit names {name}.{}, which does not exist", l.field))?;
        merge(
            prop,
            &Value::Object(l.keywords()),
            &format!("{name}.{}", l.field),
        )?;
        f32_open_ends(prop);
    }
    Ok(())
}

/// Restates the open ends of an `f32` field (`format: float`, and its `items`) as the decimals
/// the server actually tells apart. The server holds the `f32` nearest to what a client sent, so
/// `(0, ..]` refuses `1e-50` (it becomes 0): the exclusive end moves to the midpoint between the
/// bound and the next `f32` inside, exact in `f64` (2^-150 for a bound of 0), below which every
/// decimal rounds onto the bound.
fn f32_open_ends(schema: &mut Value) {
    if let Some(items) = schema.get_mut("items") {
        f32_open_ends(items);
    }
    if schema.get("format").and_then(Value::as_str) != Some("float") {
        return;
    }
    for (key, inward) in [
        ("exclusiveMinimum", f32::next_up as fn(f32) -> f32),
        ("exclusiveMaximum", f32::next_down),
    ] {
        if let Some(end) = schema.get(key).and_then(Value::as_f64) {
            let b = end as f32;
            let mid = (f64::from(b) + f64::from(inward(b))) / 2.0;
            schema[key] = json!(mid);
        }
    }
}

/// Merges the keywords of `add` into `into`, recursively for objects.
fn merge(into: &mut Value, add: &Value, at: &str) -> Result<(), String> {
    let (Some(into), Some(add)) = (into.as_object_mut(), add.as_object()) else {
        return Err(format!("{at}: not a schema object"));
    };
    for (k, v) in add {
        match into.get_mut(k) {
            None => {
                into.insert(k.clone(), v.clone());
            }
            Some(old) if old.is_object() && v.is_object() => merge(old, v, &format!("{at}.{k}"))?,
            Some(old) if old == v => {}
            // A limit may tighten a bound the Rust type implies (`minimum: 0` of a `usize`).
            Some(old)
                if matches!(k.as_str(), "minimum" | "minItems") && old.as_f64() <= v.as_f64() =>
            {
                *old = v.clone();
            }
            Some(old) => {
                return Err(format!(
                    "{at}: {k} is {old} in the schema but {v} in its limit"
                ));
            }
        }
    }
    Ok(())
}

/// `schema` with every `$ref` to a component replaced by the component itself (for
/// `/v1/ops`, whose readers want one self-contained schema per operation). Recursion stops
/// at `depth` 0 (no component of ours nests that deep; the cut keeps its `$ref`).
pub fn inline_refs(schema: &Value, components: &Map<String, Value>, depth: usize) -> Value {
    match schema {
        Value::Object(m) => {
            if let Some(Value::String(r)) = m.get("$ref")
                && let Some(name) = r.strip_prefix("#/components/schemas/")
                && let Some(target) = components.get(name)
                && depth > 0
            {
                return inline_refs(target, components, depth - 1);
            }
            Value::Object(
                m.iter()
                    .map(|(k, v)| (k.clone(), inline_refs(v, components, depth)))
                    .collect(),
            )
        }
        Value::Array(a) => Value::Array(
            a.iter()
                .map(|v| inline_refs(v, components, depth))
                .collect(),
        ),
        v => v.clone(),
    }
}

/// Documents the binary image body of an operation whose request has one required `image`
/// ([`crate::http::binary`]): the request body may be the image file itself (PNG, JPEG, PNM,
/// PFM), and every other field of the JSON request becomes a query parameter, read only with
/// such a body. String fields are taken verbatim (`?padding=reflect`); every other value is
/// JSON text (`?sigma=2.5`, `?steps=[...]`), which the document states as `content:
/// application/json`.
fn add_binary_body(
    post: &mut Value,
    request_name: &str,
    request: &Value,
    components: &Map<String, Value>,
) {
    let required: Vec<&str> = request
        .get("required")
        .and_then(Value::as_array)
        .map(|r| r.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let strings = crate::http::binary::BinarySpec::of(request, components)
        .map(|s| s.string_fields())
        .unwrap_or_default();
    let mut params = Vec::new();
    if let Some(props) = request.get("properties").and_then(Value::as_object) {
        for name in props.keys().filter(|n| *n != "image") {
            let needed = if required.contains(&name.as_str()) {
                " Required with a binary body."
            } else {
                ""
            };
            let description = format!(
                "The request field `{name}`, read only with a binary image body (`Content-Type: image/...`); a JSON body carries it instead.{needed}"
            );
            let mut p =
                json!({"name": name, "in": "query", "required": false, "description": description});
            // The request's own property, by JSON pointer: one definition for both forms.
            let schema =
                json!({"$ref": format!("#/components/schemas/{request_name}/properties/{name}")});
            if strings.contains(name) {
                p["schema"] = schema;
            } else {
                p["content"] = json!({"application/json": {"schema": schema}});
            }
            params.push(p);
        }
    }
    // After the path parameters, if any.
    let mut all = post["parameters"].as_array().cloned().unwrap_or_default();
    all.extend(params);
    post["parameters"] = Value::Array(all);
    // Answered by the connection layer, before routing: no problem body.
    post["responses"]["431"] = json!({"description": "The request head (the request line with its query string, and the headers) is over the server's limit: send long fields in a JSON body"});
    if let Some(content) = post["requestBody"]["content"].as_object_mut() {
        for media in crate::http::binary::DOCUMENTED_MEDIA_TYPES {
            content.insert(
                (*media).into(),
                json!({"schema": {"type": "string", "contentMediaType": media, "description": "The `image` field as the file itself; the other fields in the query string"}}),
            );
        }
    }
    if let Some(d) = post["description"].as_str() {
        post["description"] = json!(format!(
            "{d}\n\nThe `image` may instead be sent as the request body itself (`Content-Type: image/png`, `image/jpeg`, `image/x-portable-anymap` or `image/x-pfm`), with every other field in the query string: strings as they are (`?padding=reflect`), other values as JSON text (`?sigma=2.5`)."
        ));
    }
}

/// Adds the framework-level `encoding` field to a request schema.
fn inject_encoding(schema: &mut Value) {
    if let Some(props) = schema.get_mut("properties").and_then(Value::as_object_mut) {
        props.insert(
            "encoding".into(),
            json!({
                "description": "Encoding of output images; each operation states its default (png for images in [0, 1], raw for float fields, png16 for label maps).",
                "oneOf": [{"type": "null"}, schema_ref("Encoding")]
            }),
        );
    }
}

fn op_id(method: &str, path: &str) -> String {
    let mut s = method.to_string();
    for part in path
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|p| !p.is_empty())
    {
        s.push('_');
        s.push_str(part);
    }
    s
}

/// States `max_pixels` as the largest `width` and `height` of a raw `ImageInput` and of a Haar
/// detail level (the committed document holds the default limit; a service started with
/// another serves its own).
pub fn set_pixel_limit(doc: &mut Value, max_pixels: u64) {
    let max = json!(max_pixels.min(u64::from(u32::MAX)));
    let Some(schemas) = doc["components"]["schemas"].as_object_mut() else {
        return;
    };
    for (name, schema) in schemas.iter_mut() {
        let objects: Vec<&mut Value> = match name.as_str() {
            "ImageInput" => schema["oneOf"]
                .as_array_mut()
                .map(|f| f.iter_mut().collect())
                .unwrap_or_default(),
            "HaarLevelInput" => vec![schema],
            _ => continue,
        };
        for object in objects {
            for side in ["width", "height"] {
                if let Some(p) = object["properties"].get_mut(side) {
                    p["maximum"] = max.clone();
                }
            }
        }
    }
}

/// The document, pretty-printed with a trailing newline (the committed form).
pub fn document_json() -> String {
    to_json(&document())
}

/// `doc` pretty-printed with a trailing newline.
pub fn to_json(doc: &Value) -> String {
    let mut s = serde_json::to_string_pretty(doc).expect("document serialises");
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_component_name_has_one_schema() {
        if let Err(e) = try_document() {
            panic!("{e}");
        }
    }
}
