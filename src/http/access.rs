//! Who may call: optional API keys with per-key rate limits, and CORS (off by default).
//!
//! - **Keys** (`--api-keys FILE`): one key per line, `name key` or just `key` (its name is then
//!   `key-<line>`); blank lines and `#` comments are skipped. With keys configured every
//!   operation needs `Authorization: Bearer <key>` (401 without one or with an unknown one,
//!   `WWW-Authenticate: Bearer`); `/healthz`, `/readyz`, `/metrics`, `/openapi.json` and
//!   `/v1/ops` stay open, as do `/v2/health/live` and `/v2/health/ready`, the playground and
//!   reference pages with their assets ([`crate::http::web`]). Without keys nothing is checked.
//! - **Rate limit** (`--rate-limit R`, with keys): a token bucket per key holding up to
//!   `max(1, R)` requests and refilled at R per second; an empty bucket is a 429 with
//!   `Retry-After` (whole seconds until the next token).
//! - **CORS** (`--cors-origin ORIGIN`, repeatable, `*` for any): answers to an allowed `Origin`
//!   carry `Access-Control-Allow-Origin` and expose `Server-Timing` and `x-request-id`; a
//!   preflight `OPTIONS` from it is a 204 naming the methods and headers allowed.
//!
//! Images are never fetched from URLs: every input travels in the request.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::http::AppState;
use crate::http::error::ApiError;

/// Access settings.
#[derive(Debug, Clone, Default)]
pub struct AccessConfig {
    /// Key -> name; `None`: no keys needed.
    pub keys: Option<HashMap<String, String>>,
    /// Requests per second per key (with keys).
    pub rate_limit: Option<f64>,
    /// Origins allowed by CORS (`*`: any); empty: CORS off.
    pub cors_origins: Vec<String>,
}

/// Parses an API-key file (see the module docs).
pub fn parse_keys(text: &str) -> Result<HashMap<String, String>, String> {
    let mut keys = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let parts: Vec<&str> = line.split_whitespace().collect();
        let (name, key) = match parts[..] {
            [key] => (format!("key-{}", i + 1), key),
            [name, key] => (name.to_string(), key),
            _ => return Err(format!("line {}: expected `name key` or `key`", i + 1)),
        };
        if key.len() < 16 {
            return Err(format!(
                "line {}: a key needs at least 16 characters",
                i + 1
            ));
        }
        if keys.insert(key.to_string(), name).is_some() {
            return Err(format!("line {}: the key is listed twice", i + 1));
        }
    }
    if keys.is_empty() {
        return Err("no keys in the file".into());
    }
    Ok(keys)
}

/// Routes open without a key.
const OPEN: &[&str] = &[
    "/healthz",
    "/readyz",
    "/metrics",
    "/openapi.json",
    "/v1/ops",
    "/v2/health/live",
    "/v2/health/ready",
];

/// Token buckets, one per key name.
#[derive(Debug, Default)]
pub struct Buckets(Mutex<HashMap<String, (f64, Instant)>>);

impl Buckets {
    /// Takes a token from `name`'s bucket, or says how long until one is there.
    fn take(&self, name: &str, rate: f64) -> Result<(), Duration> {
        let cap = rate.max(1.0);
        let now = Instant::now();
        let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let (tokens, at) = g.entry(name.to_string()).or_insert((cap, now));
        *tokens = (*tokens + now.duration_since(*at).as_secs_f64() * rate).min(cap);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - *tokens) / rate))
        }
    }
}

fn allowed_origin(cfg: &AccessConfig, headers: &HeaderMap) -> Option<HeaderValue> {
    let origin = headers.get(header::ORIGIN)?;
    let o = origin.to_str().ok()?;
    cfg.cors_origins
        .iter()
        .any(|a| a == "*" || a == o)
        .then(|| origin.clone())
}

/// The access layer (see the module docs).
pub async fn check(State(app): State<AppState>, req: Request, next: Next) -> Response {
    let cfg = &app.config().access;
    let origin = allowed_origin(cfg, req.headers());
    if req.method() == Method::OPTIONS
        && let Some(o) = &origin
    {
        let mut r = StatusCode::NO_CONTENT.into_response();
        let h = r.headers_mut();
        h.insert(header::ACCESS_CONTROL_ALLOW_ORIGIN, o.clone());
        h.insert(
            header::ACCESS_CONTROL_ALLOW_METHODS,
            HeaderValue::from_static("GET, POST"),
        );
        h.insert(
            header::ACCESS_CONTROL_ALLOW_HEADERS,
            HeaderValue::from_static("authorization, content-type, accept, x-request-id"),
        );
        h.insert(
            header::ACCESS_CONTROL_MAX_AGE,
            HeaderValue::from_static("600"),
        );
        h.insert(header::VARY, HeaderValue::from_static("Origin"));
        return r;
    }
    let mut resp = match admit(&app, &req) {
        Ok(()) => next.run(req).await,
        Err(e) => e.into_response(),
    };
    if let Some(o) = origin {
        let h = resp.headers_mut();
        h.insert(header::ACCESS_CONTROL_ALLOW_ORIGIN, o);
        h.insert(
            header::ACCESS_CONTROL_EXPOSE_HEADERS,
            HeaderValue::from_static("server-timing, x-request-id, retry-after"),
        );
        h.append(header::VARY, HeaderValue::from_static("Origin"));
    }
    resp
}

fn admit(app: &AppState, req: &Request) -> Result<(), ApiError> {
    let cfg = &app.config().access;
    let Some(keys) = &cfg.keys else {
        return Ok(());
    };
    if OPEN.contains(&req.uri().path()) || crate::http::web::is_web_path(req.uri().path()) {
        return Ok(());
    }
    let unauthorized = |msg: &str| {
        let mut e = ApiError::field(StatusCode::UNAUTHORIZED, "authorization", msg);
        e.www_authenticate = true;
        e
    };
    let token = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(str::trim)
        .ok_or_else(|| unauthorized("send Authorization: Bearer <API key>"))?;
    let name = keys
        .get(token)
        .ok_or_else(|| unauthorized("unknown API key"))?;
    if let Some(rate) = cfg.rate_limit
        && let Err(wait) = app.buckets().take(name, rate)
    {
        let mut e = ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!("rate limit of {rate} requests per second for this key; retry later"),
        );
        e.retry_after = Some(wait.as_secs_f64().ceil().max(1.0) as u32);
        return Err(e);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_files_parse_and_refuse_nonsense() {
        let k = parse_keys("# ops\nalice 0123456789abcdef0\n\n0123456789abcdef1\n").unwrap();
        assert_eq!(k["0123456789abcdef0"], "alice");
        assert_eq!(k["0123456789abcdef1"], "key-4");
        assert!(parse_keys("short").is_err());
        assert!(parse_keys("a b c").is_err());
        assert!(parse_keys("x 0123456789abcdef0\ny 0123456789abcdef0").is_err());
        assert!(parse_keys("# nothing").is_err());
    }

    #[test]
    fn buckets_hold_a_burst_then_refill() {
        let b = Buckets::default();
        for _ in 0..2 {
            assert!(b.take("a", 2.0).is_ok());
        }
        let wait = b.take("a", 2.0).unwrap_err();
        assert!(wait <= Duration::from_millis(500), "{wait:?}");
        assert!(b.take("other", 2.0).is_ok(), "buckets are per key");
    }
}
