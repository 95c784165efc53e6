//! Health, readiness, metrics, the OpenAPI document and its drift from `api/`, the ops list,
//! request ids.

use serde_json::{Value, json};

use crate::common::*;

#[tokio::test]
async fn health_ready_and_ops() {
    let s = start(config()).await;
    assert_eq!(s.get("/healthz").await.status(), 200);
    assert_eq!(s.get("/readyz").await.status(), 200);
    s.state.start_draining();
    assert_eq!(s.get("/readyz").await.status(), 503);
    assert_eq!(s.get("/healthz").await.status(), 200);
    let ops: Value = s.get("/v1/ops").await.json().await.unwrap();
    let paths: Vec<&str> = ops["operations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["path"].as_str().unwrap())
        .collect();
    assert!(paths.contains(&"/v1/filter/gaussian") && paths.contains(&"/v1/filter/convolve"));
    assert!(
        ops["operations"]
            .as_array()
            .unwrap()
            .iter()
            .all(|o| !o["summary"].as_str().unwrap().is_empty())
    );
    s.stop().await;
}

#[tokio::test]
async fn request_ids_are_echoed_or_generated() {
    let s = start(config()).await;
    let resp = s
        .client
        .get(format!("{}/healthz", s.base))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(resp.headers()["x-request-id"], "abc-123");
    let resp = s.get("/healthz").await;
    let id = resp.headers()["x-request-id"].to_str().unwrap().to_string();
    assert_eq!(id.len(), 36);
    // Error answers name the id in the body too.
    let resp = s
        .client
        .post(format!("{}/v1/filter/gaussian", s.base))
        .header("x-request-id", "req-9")
        .json(&json!({"sigma": 1}))
        .send()
        .await
        .unwrap();
    let p = problem(resp, 422).await;
    assert_eq!(p["request_id"], "req-9");
    s.stop().await;
}

#[tokio::test]
async fn metrics_count_requests_and_expose_the_pool() {
    let s = start(config()).await;
    let img = raw(2, 2, 1, &[0.0, 1.0, 0.5, 0.25]);
    assert_eq!(
        s.post("/v1/filter/gaussian", &json!({"image": img, "sigma": 1}))
            .await
            .status(),
        200
    );
    assert_eq!(
        s.post("/v1/filter/gaussian", &json!({"image": img, "sigma": -1}))
            .await
            .status(),
        422
    );
    let text = s.get("/metrics").await.text().await.unwrap();
    for needle in [
        r#"fovea_http_requests_total{route="/v1/filter/gaussian",method="POST",status="200"} 1"#,
        r#"fovea_http_requests_total{route="/v1/filter/gaussian",method="POST",status="422"} 1"#,
        r#"fovea_http_request_duration_seconds_count{route="/v1/filter/gaussian"} 2"#,
        "fovea_jobs_queue_depth 0",
        "fovea_jobs_busy_workers 0",
        "fovea_jobs_workers 2",
        "fovea_jobs_rejected_total 0",
        "fovea_jobs_timed_out_total 0",
        "fovea_jobs_panicked_total 0",
        "fovea_jobs_completed_total 2",
    ] {
        assert!(text.contains(needle), "missing {needle} in\n{text}");
    }
    s.stop().await;
}

#[tokio::test]
async fn metrics_can_move_to_a_listener_of_their_own() {
    let mut cfg = config();
    cfg.metrics_elsewhere = true;
    let s = start(cfg).await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let maddr = listener.local_addr().unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(fovea::http::serve::serve_connections(
        listener,
        fovea::http::metrics_router(s.state.clone()),
        Default::default(),
        async move {
            let _ = rx.await;
        },
    ));
    let img = raw(2, 2, 1, &[0.0, 1.0, 0.5, 0.25]);
    assert_eq!(
        s.post("/v1/filter/gaussian", &json!({"image": img, "sigma": 1}))
            .await
            .status(),
        200
    );
    // Gone from the main listener and from its document; health stays.
    problem(s.get("/metrics").await, 404).await;
    let doc: Value = s.get("/openapi.json").await.json().await.unwrap();
    assert!(doc["paths"].get("/metrics").is_none());
    assert!(doc["paths"].get("/healthz").is_some());
    assert_eq!(s.get("/healthz").await.status(), 200);
    // The metrics listener counts what the main one served.
    let m = s
        .client
        .get(format!("http://{maddr}/metrics"))
        .send()
        .await
        .unwrap();
    assert_eq!(m.status(), 200);
    assert!(
        m.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("application/openmetrics-text")
    );
    let text = m.text().await.unwrap();
    let needle =
        r#"fovea_http_requests_total{route="/v1/filter/gaussian",method="POST",status="200"} 1"#;
    assert!(text.contains(needle), "missing {needle} in\n{text}");
    let other = s
        .client
        .post(format!("http://{maddr}/v1/filter/gaussian"))
        .json(&json!({"image": img, "sigma": 1}))
        .send()
        .await
        .unwrap();
    assert_eq!(
        other.status(),
        404,
        "the metrics listener serves no operation"
    );
    tx.send(()).unwrap();
    task.await.unwrap().unwrap();
    s.stop().await;
}

#[tokio::test]
async fn openapi_is_served_and_matches_the_committed_document() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.json");
    let generated = fovea::http::openapi::document_json();
    // `FOVEA_BLESS_OPENAPI=1 cargo test --test service meta::openapi` rewrites the committed copy
    // (as does `cargo run -q -- openapi > api/openapi.json`).
    if std::env::var_os("FOVEA_BLESS_OPENAPI").is_some() {
        std::fs::write(path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(path).unwrap();
    assert!(
        committed == generated,
        "api/openapi.json is out of date: run `cargo run -q -- openapi > api/openapi.json`"
    );
    // The committed document states the default pixel limit; a service started with another
    // states its own as the largest raw width and height.
    let own: Value = start(config())
        .await
        .get("/openapi.json")
        .await
        .json()
        .await
        .unwrap();
    let raw = &own["components"]["schemas"]["ImageInput"]["oneOf"][1]["properties"];
    assert_eq!(raw["width"]["maximum"], json!(config().max_pixels));
    assert_eq!(raw["height"]["maximum"], json!(config().max_pixels));
    let mut defaults = config();
    defaults.max_pixels = fovea::http::DEFAULT_MAX_PIXELS;
    let s = start(defaults).await;
    let served = s.get("/openapi.json").await.text().await.unwrap();
    assert_eq!(served, committed);
    // Every route the router serves is in the document, and nothing else.
    let doc: Value = serde_json::from_str(&served).unwrap();
    let mut documented: Vec<String> = doc["paths"].as_object().unwrap().keys().cloned().collect();
    documented.sort();
    let mut routed: Vec<String> = fovea::http::FIXED_ROUTES
        .iter()
        .map(|r| r.path.to_string())
        .collect();
    routed.extend(fovea::http::operations().iter().map(|o| o.path.to_string()));
    routed.extend(
        fovea::http::infer::v2::ROUTES
            .iter()
            .map(|(p, _, _)| p.to_string()),
    );
    routed.sort();
    assert_eq!(documented, routed);
    for path in &routed {
        let item = &doc["paths"][path];
        let resp = if let Some(post) = item.get("post") {
            s.post(&fill_path(path, post), &json!({})).await
        } else {
            s.get(&fill_path(path, &item["get"])).await
        };
        assert_ne!(resp.status(), 404, "{path} is documented but not routed");
    }
    // Every $ref resolves.
    let text = served.as_str();
    for chunk in text.split("\"$ref\": \"#/components/").skip(1) {
        let target = chunk.split('"').next().unwrap();
        let mut node = &doc["components"];
        for part in target.split('/') {
            node = &node[part];
        }
        assert!(!node.is_null(), "dangling $ref {target}");
    }
    s.stop().await;
}

/// Found by the contract fuzzing (tests/contract): `/metrics` answered
/// `application/openmetrics-text` while the document said `text/plain`.
#[tokio::test]
async fn every_get_route_answers_the_media_type_it_documents() {
    let s = start(config()).await;
    let doc: Value = s.get("/openapi.json").await.json().await.unwrap();
    let essence = |media_type: &str| media_type.split(';').next().unwrap().trim().to_string();
    let answered =
        |resp: &reqwest::Response| essence(resp.headers()["content-type"].to_str().unwrap());
    let documented = |content: &Value| -> Vec<String> {
        content
            .as_object()
            .unwrap()
            .keys()
            .map(|k| essence(k))
            .collect()
    };
    let mut checked = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        let Some(get) = item.get("get") else { continue };
        let resp = s.get(&fill_path(path, get)).await;
        assert_eq!(resp.status(), 200, "{path}");
        let ct = answered(&resp);
        let content = &get["responses"]["200"]["content"];
        assert!(
            documented(content).contains(&ct),
            "{path} answers {ct}, which its 200 answer does not document: {content}"
        );
        checked += 1;
    }
    let v2_gets = fovea::http::infer::v2::ROUTES
        .iter()
        .filter(|r| r.1 == "get")
        .count();
    assert_eq!(checked, fovea::http::FIXED_ROUTES.len() + v2_gets);
    s.state.start_draining();
    let resp = s.get("/readyz").await;
    assert_eq!(resp.status(), 503);
    let ct = answered(&resp);
    let content = &doc["paths"]["/readyz"]["get"]["responses"]["503"]["content"];
    assert!(
        documented(content).contains(&ct),
        "/readyz answers 503 as {ct}: {content}"
    );
    s.stop().await;
}
