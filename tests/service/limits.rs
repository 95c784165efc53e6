//! The document's numeric limits are the server's: for every bounded number of every
//! operation's request (and of the objects its example holds), a value just outside the
//! document's range is a 422 (also where the example's other fields leave it unused), and the
//! range's own ends are never refused as out of range. A 422 at an end about something else (a value that needs a companion field, a
//! cross-field rule such as `max_disparity > min_disparity`) still accepts the value.

use serde_json::{Map, Value, json};

use crate::common::*;

/// `schema` with a `$ref` resolved, and a `oneOf` reduced to its object branch (a nullable
/// object, or the object form of a field with several forms).
fn resolve<'a>(schema: &'a Value, comps: &'a Map<String, Value>) -> &'a Value {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        return resolve(&comps[r.trim_start_matches("#/components/schemas/")], comps);
    }
    if let Some(b) = schema.get("oneOf").and_then(Value::as_array)
        && let Some(object) = b
            .iter()
            .map(|b| resolve(b, comps))
            .find(|b| b.get("properties").is_some())
    {
        return object;
    }
    schema
}

/// A bounded number: its path in the body, whether it is an integer, and its bounds
/// `(value, exclusive)`.
struct Bounded {
    path: Vec<String>,
    integer: bool,
    min: (f64, bool),
    max: (f64, bool),
}

fn is_type(s: &Value, t: &str) -> bool {
    match &s["type"] {
        Value::String(x) => x == t,
        Value::Array(a) => a.iter().any(|x| x == t),
        _ => false,
    }
}

/// Every bounded number of `schema`'s properties, and of the objects the example `ex` holds.
fn bounded(
    schema: &Value,
    ex: &Value,
    comps: &Map<String, Value>,
    path: &mut Vec<String>,
    out: &mut Vec<Bounded>,
) {
    let Some(props) = resolve(schema, comps)
        .get("properties")
        .and_then(Value::as_object)
    else {
        return;
    };
    for (name, p) in props {
        path.push(name.clone());
        let bound = |inclusive: &str, exclusive: &str| {
            p.get(inclusive)
                .map(|v| (v.as_f64().unwrap(), false))
                .or_else(|| p.get(exclusive).map(|v| (v.as_f64().unwrap(), true)))
        };
        let integer = is_type(p, "integer");
        if (integer || is_type(p, "number"))
            && let (Some(min), Some(max)) = (
                bound("minimum", "exclusiveMinimum"),
                bound("maximum", "exclusiveMaximum"),
            )
        {
            out.push(Bounded {
                path: path.clone(),
                integer,
                min,
                max,
            });
        }
        if let Some(sub) = ex.get(name)
            && sub.is_object()
        {
            bounded(p, sub, comps, path, out);
        }
        path.pop();
    }
}

fn with(example: &Value, path: &[String], v: f64, integer: bool) -> Value {
    let mut body = example.clone();
    let mut at = &mut body;
    for p in &path[..path.len() - 1] {
        at = &mut at[p.as_str()];
    }
    at[path[path.len() - 1].as_str()] = if integer { json!(v as i64) } else { json!(v) };
    body
}

/// One step beyond (or inside) a bound: 1 for integers, a small fraction of the bound else.
fn step(b: f64, integer: bool) -> f64 {
    if integer {
        1.0
    } else {
        (b.abs() * 1e-3).max(1e-3)
    }
}

#[tokio::test]
async fn documented_ranges_are_the_checked_ranges() {
    let s = start(config()).await;
    let doc: Value = s.get("/openapi.json").await.json().await.unwrap();
    let comps = doc["components"]["schemas"].as_object().unwrap().clone();
    let mut failures = Vec::new();
    let mut probed = 0;
    for (route, item) in doc["paths"].as_object().unwrap() {
        let Some(post) = item.get("post") else {
            continue;
        };
        let body = &post["requestBody"]["content"]["application/json"];
        let example = &body["example"];
        let route = &fill_path(route, post);
        let mut found = Vec::new();
        bounded(&body["schema"], example, &comps, &mut vec![], &mut found);
        for b in found {
            let name = b.path.join(".");
            let (lo, lo_open) = b.min;
            let (hi, hi_open) = b.max;
            let outside = [
                if lo_open {
                    lo
                } else {
                    lo - step(lo, b.integer)
                },
                if hi_open {
                    hi
                } else {
                    hi + step(hi, b.integer)
                },
            ];
            for v in outside {
                probed += 1;
                let resp = s.post(route, &with(example, &b.path, v, b.integer)).await;
                let status = resp.status().as_u16();
                let p: Value = resp.json().await.unwrap_or_default();
                // Refused; naming another field is a combination the example makes (a flat
                // `size` beside its `footprint`), which refuses the request as well.
                if status != 422 {
                    failures.push(format!("{route} {name} = {v} (outside): {status} {p}"));
                }
            }
            let inside = [
                if lo_open {
                    lo + step(lo, b.integer)
                } else {
                    lo
                },
                if hi_open {
                    hi - step(hi, b.integer)
                } else {
                    hi
                },
            ];
            for v in inside {
                probed += 1;
                let resp = s.post(route, &with(example, &b.path, v, b.integer)).await;
                let status = resp.status().as_u16();
                let p: Value = resp.json().await.unwrap_or_default();
                let out_of_range = p["errors"].as_array().is_some_and(|e| {
                    e.iter().any(|e| {
                        e["field"].as_str().is_some_and(|f| f.starts_with(&name))
                            && e["message"]
                                .as_str()
                                .is_some_and(|m| m.starts_with("must be in"))
                    })
                });
                if status == 422 && out_of_range || status == 500 {
                    failures.push(format!("{route} {name} = {v} (inside): {status} {p}"));
                }
            }
        }
    }
    println!("{probed} bounded values sent");
    assert!(probed > 100, "only {probed} bounded values probed");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    s.stop().await;
}
