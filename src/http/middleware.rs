//! The layer every request passes: request id, access log, metrics, default `Server-Timing`.

use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, header};
use axum::middleware::Next;
use axum::response::Response;

use crate::http::AppState;

/// The request's id: the client's `x-request-id` when it sent a sane one, else a new UUID.
#[derive(Clone, Debug)]
pub struct RequestId(pub String);

/// Header carrying the request id both ways.
pub const REQUEST_ID: &str = "x-request-id";

fn sane_id(v: &HeaderValue) -> Option<String> {
    let s = v.to_str().ok()?;
    (!s.is_empty() && s.len() <= 128 && s.bytes().all(|b| b.is_ascii_graphic()))
        .then(|| s.to_string())
}

/// Assigns the request id, and after the answer: echoes it, adds an all-zero `Server-Timing` to
/// `/v1` answers that have none (errors raised before a job ran), records metrics and logs one
/// line with id, method, route, status and timings.
pub async fn observe(State(app): State<AppState>, mut req: Request, next: Next) -> Response {
    let start = Instant::now();
    let id = req
        .headers()
        .get(REQUEST_ID)
        .and_then(sane_id)
        .unwrap_or_else(|| uuid::Uuid::new_v4().to_string());
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_string())
        .unwrap_or_else(|| "unmatched".to_string());
    let method = req.method().as_str().to_string();
    let is_v1 = req.uri().path().starts_with("/v1/");
    req.extensions_mut().insert(RequestId(id.clone()));
    let mut resp = next.run(req).await;
    let headers = resp.headers_mut();
    // While draining, every answer closes its connection: no idle keep-alive connection is
    // left for a load balancer to reuse when the listener stops.
    if app.draining() {
        headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    if let Ok(v) = HeaderValue::from_str(&id) {
        headers.insert(REQUEST_ID, v);
    }
    if is_v1 && !headers.contains_key("server-timing") {
        headers.insert(
            "server-timing",
            HeaderValue::from_static("queue;dur=0, decode;dur=0, kernel;dur=0, encode;dur=0"),
        );
    }
    let status = resp.status().as_u16();
    let elapsed = start.elapsed().as_secs_f64();
    app.metrics().observe(&route, &method, status, elapsed);
    let timing = resp
        .headers()
        .get("server-timing")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    tracing::info!(
        request_id = %id,
        method = %method,
        route = %route,
        status,
        ms = format_args!("{:.3}", elapsed * 1e3),
        timing = %timing,
        "request"
    );
    resp
}
