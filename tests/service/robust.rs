//! Every operation, fed its own documented example with tiny or degenerate images and with
//! malformed bodies, answers a problem or a success: never a 500 (a panic) or a dropped connection.

use serde_json::{Value, json};

use crate::common::*;

/// Replaces every image object of `v` (an object with `data` or `raw`) by `img`.
fn swap_images(v: &mut Value, img: &Value) {
    match v {
        Value::Object(m) => {
            if m.contains_key("data") || m.contains_key("raw") {
                *v = img.clone();
                return;
            }
            for (_, x) in m.iter_mut() {
                swap_images(x, img);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(|x| swap_images(x, img)),
        _ => {}
    }
}

#[tokio::test]
async fn no_operation_panics_on_tiny_or_malformed_input() {
    let s = start(config()).await;
    let images = [
        raw(1, 1, 1, &[0.5]),
        raw(1, 1, 3, &[0.1, 0.5, 0.9]),
        raw(2, 1, 2, &[0.0, 1.0, -1.0, 2.0]),
        raw(3, 2, 4, &[f32::NAN; 24]),
        raw(17, 1, 1, &[0.25; 17]),
        raw(1, 9, 3, &[1.0; 27]),
    ];
    let mut statuses = std::collections::BTreeMap::new();
    for op in fovea::http::operations() {
        let bodies: Vec<Value> = images
            .iter()
            .map(|img| {
                let mut b = op.example.clone();
                swap_images(&mut b, img);
                b
            })
            .chain([
                json!({}),
                json!({"image": 5}),
                json!(null),
                json!({"image": {"data": ""}}),
            ])
            .collect();
        for body in bodies {
            let resp = s.post(op.path, &body).await;
            let status = resp.status().as_u16();
            assert_ne!(status, 500, "{} answered 500 to {body}", op.path);
            assert!(
                status == 200 || (400..500).contains(&status),
                "{} answered {status}",
                op.path
            );
            *statuses.entry(status).or_insert(0) += 1;
        }
    }
    println!("statuses: {statuses:?}");
    s.stop().await;
}
