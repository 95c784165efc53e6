//! The served OpenAPI document tells the truth: every operation's documented example runs as
//! written (200), every enum value the document lists for a request field is accepted, and an
//! undocumented value is a 422 naming the field.

use serde_json::{Map, Value};

use crate::common::*;

/// `schema` with a `$ref` (or a nullable `oneOf` / `anyOf` around one) resolved to its target.
fn resolve<'a>(schema: &'a Value, comps: &'a Map<String, Value>) -> &'a Value {
    if let Some(r) = schema.get("$ref").and_then(Value::as_str) {
        let name = r.trim_start_matches("#/components/schemas/");
        return resolve(&comps[name], comps);
    }
    schema
}

/// The branches of a schema: itself, or the resolved members of its `oneOf` / `anyOf`.
fn branches<'a>(schema: &'a Value, comps: &'a Map<String, Value>) -> Vec<&'a Value> {
    let s = resolve(schema, comps);
    for key in ["oneOf", "anyOf", "allOf"] {
        if let Some(a) = s.get(key).and_then(Value::as_array) {
            return a.iter().flat_map(|b| branches(b, comps)).collect();
        }
    }
    vec![s]
}

/// Every (path, values) of an enum-valued field reachable from `schema` through objects that
/// the example `ex` holds.
fn enum_fields(
    schema: &Value,
    ex: &Value,
    comps: &Map<String, Value>,
    path: &mut Vec<String>,
    out: &mut Vec<(Vec<String>, Vec<Value>)>,
) {
    for b in branches(schema, comps) {
        if let Some(values) = b.get("enum").and_then(Value::as_array) {
            let values: Vec<Value> = values.iter().filter(|v| !v.is_null()).cloned().collect();
            if !values.is_empty() && !path.is_empty() {
                out.push((path.clone(), values));
            }
        }
        let (Some(props), Some(exo)) = (
            b.get("properties").and_then(Value::as_object),
            ex.as_object(),
        ) else {
            continue;
        };
        // Only the branch the example takes (its properties are all in the branch).
        if !exo.keys().all(|k| props.contains_key(k)) {
            continue;
        }
        for (name, p) in props {
            path.push(name.clone());
            let sub = exo.get(name).cloned().unwrap_or(Value::Null);
            enum_fields(p, &sub, comps, path, out);
            path.pop();
        }
    }
}

fn set(body: &mut Value, path: &[String], v: Value) {
    let mut at = body;
    for p in &path[..path.len() - 1] {
        at = &mut at[p.as_str()];
    }
    at[path[path.len() - 1].as_str()] = v;
}

#[tokio::test]
async fn every_example_runs_and_every_documented_enum_value_is_accepted() {
    let s = start(config()).await;
    let doc: Value = s.get("/openapi.json").await.json().await.unwrap();
    let comps = doc["components"]["schemas"].as_object().unwrap().clone();
    let mut failures = Vec::new();
    let mut checked = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        let Some(post) = item.get("post") else {
            continue;
        };
        let body = &post["requestBody"]["content"]["application/json"];
        let example = body["example"].clone();
        let path = &fill_path(path, post);
        let resp = s.post(path, &example).await;
        let status = resp.status().as_u16();
        if status != 200 {
            let text = resp.text().await.unwrap_or_default();
            failures.push(format!("{path}: example answered {status}: {text:.300}"));
            continue;
        }
        let mut found = Vec::new();
        enum_fields(&body["schema"], &example, &comps, &mut vec![], &mut found);
        for (field, values) in found {
            let name = field.join(".");
            for v in &values {
                let mut b = example.clone();
                set(&mut b, &field, v.clone());
                let resp = s.post(path, &b).await;
                let status = resp.status().as_u16();
                checked += 1;
                if status == 200 {
                    continue;
                }
                let text = resp.text().await.unwrap_or_default();
                // A 422 that knows the value but refuses this combination (a `separable`
                // method for a kernel of rank 2, a 2-channel flow as png) still accepts it;
                // serde's "unknown variant" is the server not knowing a value the document
                // offers.
                if status != 422 || text.contains("unknown variant") {
                    failures.push(format!("{path} {name} = {v}: {status} {text:.300}"));
                } else {
                    println!("{path} {name} = {v}: accepted, refused here: {text:.160}");
                }
            }
            let mut b = example.clone();
            set(
                &mut b,
                &field,
                Value::String("not-a-documented-value".into()),
            );
            let resp = s.post(path, &b).await;
            let status = resp.status().as_u16();
            let p: Value = resp.json().await.unwrap_or_default();
            if status != 422
                || !fields(&p)
                    .iter()
                    .any(|f| f.ends_with(field.last().unwrap()))
            {
                failures.push(format!("{path} {name} = undocumented: {status} {p}"));
            }
        }
    }
    println!("{checked} documented enum values sent");
    assert!(checked > 50, "only {checked} enum values found");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    s.stop().await;
}
