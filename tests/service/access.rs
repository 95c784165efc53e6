//! API keys (401 without one), per-key rate limits (429 with Retry-After), open health and
//! document routes, and CORS when configured (off by default).

use std::collections::HashMap;

use fovea::http::access::AccessConfig;
use serde_json::json;

use crate::common::*;

const KEY: &str = "test-key-0123456789abcdef";

fn keyed(rate: Option<f64>) -> fovea::http::ServiceConfig {
    let mut cfg = config();
    cfg.access = AccessConfig {
        keys: Some(HashMap::from([(KEY.to_string(), "tests".to_string())])),
        rate_limit: rate,
        cors_origins: vec!["https://app.example".into()],
    };
    cfg
}

fn body() -> serde_json::Value {
    json!({"image": data(&home_jpg()), "sigma": 1.0})
}

#[tokio::test]
async fn operations_need_a_known_key_and_open_routes_stay_open() {
    let s = start(keyed(None)).await;
    let url = format!("{}/v1/filter/gaussian", s.base);
    let r = s.client.post(&url).json(&body()).send().await.unwrap();
    assert_eq!(r.headers()["www-authenticate"], "Bearer");
    let p = problem(r, 401).await;
    assert_eq!(fields(&p), ["authorization"]);
    let r = s
        .client
        .post(&url)
        .bearer_auth("not-a-key-0123456789")
        .json(&body())
        .send()
        .await
        .unwrap();
    problem(r, 401).await;
    let r = s
        .client
        .post(&url)
        .bearer_auth(KEY)
        .json(&body())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    for path in [
        "/healthz",
        "/readyz",
        "/metrics",
        "/openapi.json",
        "/v1/ops",
    ] {
        assert_eq!(s.get(path).await.status(), 200, "{path}");
    }
    s.stop().await;
}

#[tokio::test]
async fn a_key_over_its_rate_gets_429_with_retry_after() {
    let s = start(keyed(Some(2.0))).await;
    let url = format!("{}/v1/filter/gaussian", s.base);
    let mut statuses = Vec::new();
    let mut retry = None;
    for _ in 0..4 {
        let r = s
            .client
            .post(&url)
            .bearer_auth(KEY)
            .json(&body())
            .send()
            .await
            .unwrap();
        statuses.push(r.status().as_u16());
        if r.status() == 429 {
            retry = r.headers().get("retry-after").cloned();
        }
    }
    // A bucket of 2: the first two pass; the next ones (well within a second) do not.
    assert_eq!(&statuses[..2], &[200, 200], "{statuses:?}");
    assert!(statuses[2..].contains(&429), "{statuses:?}");
    assert_eq!(retry.unwrap(), "1");
    s.stop().await;
}

#[tokio::test]
async fn cors_answers_allowed_origins_only() {
    let s = start(keyed(None)).await;
    let url = format!("{}/v1/filter/gaussian", s.base);
    let pre = s
        .client
        .request(reqwest::Method::OPTIONS, &url)
        .header("origin", "https://app.example")
        .header("access-control-request-method", "POST")
        .send()
        .await
        .unwrap();
    assert_eq!(pre.status(), 204);
    assert_eq!(
        pre.headers()["access-control-allow-origin"],
        "https://app.example"
    );
    assert!(
        pre.headers()["access-control-allow-headers"]
            .to_str()
            .unwrap()
            .contains("authorization")
    );
    let r = s
        .client
        .post(&url)
        .header("origin", "https://app.example")
        .bearer_auth(KEY)
        .json(&body())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(
        r.headers()["access-control-allow-origin"],
        "https://app.example"
    );
    let other = s
        .client
        .post(&url)
        .header("origin", "https://evil.example")
        .bearer_auth(KEY)
        .json(&body())
        .send()
        .await
        .unwrap();
    assert!(other.headers().get("access-control-allow-origin").is_none());
    s.stop().await;
    // Off by default: no CORS headers, no preflight answer.
    let s = start(config()).await;
    let pre = s
        .client
        .request(
            reqwest::Method::OPTIONS,
            format!("{}/v1/filter/gaussian", s.base),
        )
        .header("origin", "https://app.example")
        .send()
        .await
        .unwrap();
    assert_eq!(pre.status(), 405);
    assert!(pre.headers().get("access-control-allow-origin").is_none());
    s.stop().await;
}
