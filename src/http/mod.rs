//! The HTTP layer: decode and validate, schedule on the pool, encode.
//!
//! - [`app`] builds the router (`fn app(state) -> Router`, so tests can drive it without a socket);
//!   [`serve`] runs it on a listener until a shutdown future resolves, then drains.
//! - One module per family (`filter`, ...) holds its request/response types, validation and
//!   [`op::Operation`] impls; [`op`] is the one generic handler they all go through.
//! - [`codec`] images in and out, [`error`] problem+json, [`middleware`] request id / log /
//!   metrics, [`metrics`] Prometheus, [`openapi`] the document generated from the same registry
//!   the router is built from, [`web`] the playground and reference pages.

pub mod access;
pub mod binary;
pub mod calibrate;
pub mod codec;
pub mod color;
pub mod cost;
pub mod error;
pub mod examples;
pub mod filter;
pub mod flow;
pub mod fourier;
pub mod geometry;
pub mod infer;
pub mod limits;
pub mod metrics;
pub mod middleware;
pub mod op;
pub mod openapi;
pub mod params;
pub mod restore;
pub mod segment;
pub mod serve;
pub mod shading;
pub mod stereo;
pub mod web;
pub mod with_image;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Serialize;

use crate::http::error::ApiError;
use crate::jobs::{Pool, PoolConfig};

/// The default of [`ServiceConfig::max_pixels`] (32 Mi pixels), which the committed document states.
pub const DEFAULT_MAX_PIXELS: u64 = 32 << 20;

/// The default of [`ServiceConfig::drain_delay`]: longer than `docker/k8s.yaml`'s readiness
/// probe needs to see a 503 twice (period 5 s x failure threshold 2, timeout 1 s) plus a margin
/// for the endpoint change to reach every node.
pub const DEFAULT_DRAIN_DELAY: Duration = Duration::from_secs(15);

/// Service settings the handlers need.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// Worker threads and queue length.
    pub pool: PoolConfig,
    /// Largest accepted request body.
    pub max_body_bytes: usize,
    /// Largest accepted image (`width * height`), checked from headers before decoding.
    pub max_pixels: u64,
    /// Per-request deadline (queue time included).
    pub deadline: Duration,
    /// After a shutdown request, how long the service keeps accepting and serving with
    /// `/readyz` at 503, so load balancers stop sending before it stops accepting.
    pub drain_delay: Duration,
    /// Connection cap and read timeouts ([`serve::ConnectionLimits`]).
    pub connections: serve::ConnectionLimits,
    /// API keys, rate limits, CORS ([`access`]).
    pub access: access::AccessConfig,
    /// Largest estimated peak memory of one job ([`op::Operation::peak_bytes`]); 422 beyond.
    pub max_job_bytes: u64,
    /// Budget of estimated memory over the running jobs: a job that does not fit waits, up to
    /// shortly before its deadline, then gets 503 with `Retry-After`.
    pub max_memory: u64,
    /// `/metrics` is served on a listener of its own ([`metrics_router`], `--metrics-addr`):
    /// the main listener answers it 404 and its OpenAPI document leaves it out.
    pub metrics_elsewhere: bool,
}

/// The default of [`ServiceConfig::max_job_bytes`] (4 GiB).
pub const DEFAULT_MAX_JOB_BYTES: u64 = 4 << 30;
/// The default of [`ServiceConfig::max_memory`] (8 GiB).
pub const DEFAULT_MAX_MEMORY: u64 = 8 << 30;

impl Default for ServiceConfig {
    fn default() -> Self {
        let workers = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self {
            pool: PoolConfig {
                workers,
                queue: 4 * workers,
            },
            max_body_bytes: 128 << 20,
            max_pixels: DEFAULT_MAX_PIXELS,
            deadline: Duration::from_secs(30),
            drain_delay: DEFAULT_DRAIN_DELAY,
            connections: serve::ConnectionLimits::default(),
            access: access::AccessConfig::default(),
            max_job_bytes: DEFAULT_MAX_JOB_BYTES,
            max_memory: DEFAULT_MAX_MEMORY,
            metrics_elsewhere: false,
        }
    }
}

struct Inner {
    config: ServiceConfig,
    pool: Pool,
    metrics: metrics::Metrics,
    draining: AtomicBool,
    /// Set by [`AppState::skip_drain_delay`].
    skip_drain_delay: AtomicBool,
    /// Per-key rate-limit buckets.
    buckets: access::Buckets,
    /// When `/readyz` was last asked (a load balancer or orchestrator probing readiness).
    last_readyz: std::sync::Mutex<Option<std::time::Instant>>,
    /// The models served (`/v2`, `/v1/infer`).
    models: Arc<crate::infer::Registry>,
}

/// Shared state of every handler.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

impl AppState {
    /// Starts the worker pool; serves the built-in models.
    pub fn new(config: ServiceConfig) -> Self {
        Self::with_models(config, crate::infer::Registry::builtin())
    }

    /// Starts the worker pool; serves `models`.
    pub fn with_models(config: ServiceConfig, models: crate::infer::Registry) -> Self {
        let pool = Pool::with_memory(config.pool, config.max_memory);
        let metrics = metrics::Metrics::new(pool.stats().clone(), pool.config().workers)
            .with_memory(pool.memory().clone());
        Self(Arc::new(Inner {
            config,
            pool,
            metrics,
            draining: AtomicBool::new(false),
            skip_drain_delay: AtomicBool::new(false),
            buckets: access::Buckets::default(),
            last_readyz: std::sync::Mutex::new(None),
            models: Arc::new(models),
        }))
    }
    /// The models served.
    pub fn models(&self) -> &Arc<crate::infer::Registry> {
        &self.0.models
    }
    /// The settings.
    pub fn config(&self) -> &ServiceConfig {
        &self.0.config
    }
    /// The worker pool.
    pub fn pool(&self) -> &Pool {
        &self.0.pool
    }
    /// The metrics.
    pub fn metrics(&self) -> &metrics::Metrics {
        &self.0.metrics
    }
    /// The rate-limit buckets.
    pub fn buckets(&self) -> &access::Buckets {
        &self.0.buckets
    }
    /// Marks the service as draining: `/readyz` answers 503 from now on.
    pub fn start_draining(&self) {
        self.0.draining.store(true, Ordering::Relaxed);
    }
    /// Whether the service is draining.
    pub fn draining(&self) -> bool {
        self.0.draining.load(Ordering::Relaxed)
    }
    /// Makes the coming (or current) shutdown skip the drain delay: a person at a terminal
    /// pressing Ctrl-C has no load balancer to wait for.
    pub fn skip_drain_delay(&self) {
        self.0.skip_drain_delay.store(true, Ordering::Relaxed);
    }
}

/// Every operation served, in the order of `/v1/ops`.
pub fn operations() -> Vec<op::OpEntry> {
    let mut ops = Vec::new();
    ops.extend(filter::ops());
    ops.extend(fourier::ops());
    ops.extend(restore::ops());
    ops.extend(color::ops());
    ops.extend(stereo::ops());
    ops.extend(flow::ops());
    ops.extend(segment::ops());
    ops.extend(geometry::ops());
    ops.extend(shading::ops());
    ops.extend(calibrate::ops());
    ops.extend(infer::ops());
    ops
}

/// A route that is not an operation: path, summary, media type of its 200 answer.
pub struct FixedRoute {
    /// Path.
    pub path: &'static str,
    /// One line.
    pub summary: &'static str,
    /// Media type of the answer.
    pub media_type: &'static str,
    /// Whether it can answer 503.
    pub may_503: bool,
}

/// The media type of `/metrics` (the OpenMetrics text exposition format, which Prometheus
/// scrapes natively).
pub const METRICS_MEDIA_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// The `GET` routes beside the operations; the router and the document both read this table.
pub const FIXED_ROUTES: &[FixedRoute] = &[
    FixedRoute {
        path: "/healthz",
        summary: "Liveness: 200 while the process lives",
        media_type: "text/plain",
        may_503: false,
    },
    FixedRoute {
        path: "/readyz",
        summary: "Readiness: 200 once the pool runs, 503 while draining",
        media_type: "text/plain",
        may_503: true,
    },
    FixedRoute {
        path: "/metrics",
        summary: "Prometheus metrics (OpenMetrics text format), names prefixed fovea_",
        media_type: METRICS_MEDIA_TYPE,
        may_503: false,
    },
    FixedRoute {
        path: "/openapi.json",
        summary: "This OpenAPI document",
        media_type: "application/json",
        may_503: false,
    },
    FixedRoute {
        path: "/v1/ops",
        summary: "Every operation: path, one-line summary, a runnable example and its request schema",
        media_type: "application/json",
        may_503: false,
    },
];

/// One line of `/v1/ops`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct OpSummary {
    /// `POST` path.
    pub path: &'static str,
    /// One line.
    pub summary: &'static str,
    /// Whether `Accept: image/png` returns the main image as the body.
    pub binary_image: bool,
    /// Whether the operation also takes its `image` as a binary body (`Content-Type:
    /// image/png`, ...) with the other fields in the query string.
    pub binary_body: bool,
    /// The path the example runs at: `path` with each path parameter (`{model}`, say) replaced
    /// by its documented example; equal to `path` when it has none.
    pub example_path: String,
    /// A request body that runs as written (the OpenAPI document's example).
    #[schema(value_type = Object)]
    pub example: serde_json::Value,
    /// The JSON Schema of the request body, self-contained (components inlined), with every
    /// parameter's type, range, default and description.
    #[schema(value_type = Object)]
    pub request: serde_json::Value,
}

/// `/v1/ops`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct OpsList {
    /// Every operation.
    pub operations: Vec<OpSummary>,
}

/// The router with every route and layer.
pub fn app(state: AppState) -> Router {
    router(state, operations())
}

/// The router for a given list of operations (tests add their own, e.g. one that panics).
pub fn router(state: AppState, ops: Vec<op::OpEntry>) -> Router {
    let mut doc = openapi::document();
    openapi::set_pixel_limit(&mut doc, state.config().max_pixels);
    if state.config().metrics_elsewhere
        && let Some(paths) = doc["paths"].as_object_mut()
    {
        paths.remove("/metrics");
    }
    let components = doc["components"]["schemas"]
        .as_object()
        .cloned()
        .unwrap_or_default();
    let list = OpsList {
        operations: ops
            .iter()
            .map(|o| {
                let own = o
                    .schemas
                    .iter()
                    .find(|(n, _)| *n == o.request_name)
                    .and_then(|(_, s)| serde_json::to_value(s).ok());
                let schema = components
                    .get(&o.request_name)
                    .cloned()
                    .or(own)
                    .unwrap_or_default();
                OpSummary {
                    path: o.path,
                    summary: o.summary,
                    binary_image: o.main_image,
                    binary_body: o.binary_body,
                    example_path: o.example_path(),
                    example: o.example.clone(),
                    request: openapi::inline_refs(&schema, &components, 8),
                }
            })
            .collect(),
    };
    let list = Arc::new(serde_json::to_vec(&list).expect("ops list serialises"));
    let spec = Arc::new(openapi::to_json(&doc));
    let mut router = Router::new();
    for route in FIXED_ROUTES {
        router = match route.path {
            "/healthz" => router.route(route.path, get(|| async { "ok\n" })),
            "/readyz" => router.route(route.path, get(readyz)),
            "/metrics" if state.config().metrics_elsewhere => router,
            "/metrics" => router.route(route.path, get(metrics_text)),
            "/openapi.json" => {
                let spec = spec.clone();
                router.route(
                    route.path,
                    get(move || async move { json_bytes(spec.as_bytes().to_vec()) }),
                )
            }
            "/v1/ops" => {
                let list = list.clone();
                router.route(
                    route.path,
                    get(move || async move { json_bytes(list.to_vec()) }),
                )
            }
            other => unreachable!("fixed route {other} has no handler"),
        };
    }
    for op in ops {
        router = router.route(op.path, op.route);
    }
    router = web::routes(router);
    router = infer::v2::routes(router);
    let max_body = state.config().max_body_bytes;
    let body_timeout = state.config().connections.body_read_timeout;
    router
        .fallback(|| async {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "no such route; GET /v1/ops lists the operations",
            )
        })
        .method_not_allowed_fallback(|| async {
            ApiError::new(
                StatusCode::METHOD_NOT_ALLOWED,
                "method not allowed on this route",
            )
        })
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            access::check,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            middleware::observe,
        ))
        .layer(DefaultBodyLimit::max(max_body))
        .layer(axum::middleware::map_request(
            move |req: axum::extract::Request| async move {
                req.map(|b| axum::body::Body::new(serve::DeadlineBody::new(b, body_timeout)))
            },
        ))
        .with_state(state)
}

fn json_bytes(body: Vec<u8>) -> Response {
    let mut r = (StatusCode::OK, body).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    r
}

/// A shutdown waits the drain delay only when something probed `/readyz` this recently.
pub const PROBED_WITHIN: Duration = Duration::from_secs(60);

async fn readyz(State(app): State<AppState>) -> Response {
    if let Ok(mut t) = app.0.last_readyz.lock() {
        *t = Some(std::time::Instant::now());
    }
    if app.draining() {
        (StatusCode::SERVICE_UNAVAILABLE, "draining\n").into_response()
    } else {
        (StatusCode::OK, "ready\n").into_response()
    }
}

/// The router of a separate metrics listener (`--metrics-addr`): `GET /metrics` (the same
/// counters as the service's) and `GET /healthz`; everything else 404.
pub fn metrics_router(state: AppState) -> Router {
    Router::new()
        .route("/metrics", get(metrics_text))
        .route("/healthz", get(|| async { "ok\n" }))
        .fallback(|| async {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "this is the metrics listener: GET /metrics",
            )
        })
        .with_state(state)
}

async fn metrics_text(State(app): State<AppState>) -> Response {
    let mut r = (StatusCode::OK, app.metrics().render()).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(METRICS_MEDIA_TYPE),
    );
    r
}

/// Serves `state` on `listener` until `shutdown` resolves; then stops accepting, marks the
/// service as draining and lets in-flight requests finish (each is bounded by its deadline).
pub async fn serve(
    state: AppState,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    serve_router(state.clone(), app(state), listener, shutdown).await
}

/// [`serve`] with a router of the caller's ([`router`]).
pub async fn serve_router(
    state: AppState,
    router: Router,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let drain_state = state.clone();
    let signal = async move {
        shutdown.await;
        drain_state.start_draining();
        let delay = drain_state.config().drain_delay;
        let probed = drain_state
            .0
            .last_readyz
            .lock()
            .ok()
            .and_then(|t| *t)
            .is_some_and(|t| t.elapsed() <= PROBED_WITHIN);
        if !delay.is_zero() && !probed {
            tracing::info!(
                "shutdown requested: no readiness probe in the last 60 s, so no drain delay"
            );
        }
        if !delay.is_zero() && probed && !drain_state.0.skip_drain_delay.load(Ordering::Relaxed) {
            tracing::info!(
                drain_delay_ms = delay.as_millis() as u64,
                "shutdown requested: /readyz answers 503; still serving for the drain delay"
            );
            tokio::time::sleep(delay).await;
        }
        tracing::info!("no longer accepting: finishing in-flight requests");
    };
    serve::serve_connections(listener, router, state.config().connections, signal).await?;
    tracing::info!("all requests answered; stopping");
    Ok(())
}
