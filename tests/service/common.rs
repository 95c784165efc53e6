//! Test harness.

use std::io::Cursor;
use std::time::Duration;

use base64::Engine as _;
use fovea::http::codec::B64;
use fovea::http::op::OpEntry;
use fovea::http::{AppState, ServiceConfig, router, serve_router};
use fovea::jobs::PoolConfig;
use serde_json::{Value, json};
use tokio::sync::oneshot;

/// A running in-process server.
pub struct Server {
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    /// A client without proxies.
    pub client: reqwest::Client,
    /// The service state (pool counters).
    pub state: AppState,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<std::io::Result<()>>>,
}

/// A small config: 2 workers, queue 4, 30 s deadline.
pub fn config() -> ServiceConfig {
    ServiceConfig {
        pool: PoolConfig {
            workers: 2,
            queue: 4,
        },
        max_body_bytes: 32 << 20,
        max_pixels: 1 << 22,
        deadline: Duration::from_secs(30),
        drain_delay: Duration::ZERO,
        connections: Default::default(),
        access: Default::default(),
        max_job_bytes: fovea::http::DEFAULT_MAX_JOB_BYTES,
        max_memory: fovea::http::DEFAULT_MAX_MEMORY,
        metrics_elsewhere: false,
    }
}

/// Starts a server with every operation.
pub async fn start(config: ServiceConfig) -> Server {
    start_with(config, fovea::http::operations()).await
}

/// Starts a server with the given operations.
pub async fn start_with(config: ServiceConfig, ops: Vec<OpEntry>) -> Server {
    start_state(AppState::new(config), ops).await
}

/// Starts a server on `state` (e.g. with its own models) with the given operations.
pub async fn start_state(state: AppState, ops: Vec<OpEntry>) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = router(state.clone(), ops);
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(serve_router(state.clone(), app, listener, async move {
        let _ = rx.await;
    }));
    Server {
        base: format!("http://{addr}"),
        client: reqwest::Client::builder().no_proxy().build().unwrap(),
        state,
        stop: Some(tx),
        task: Some(task),
    }
}

impl Server {
    /// POSTs a JSON body to `path`.
    pub async fn post(&self, path: &str, body: &Value) -> reqwest::Response {
        self.client
            .post(format!("{}{path}", self.base))
            .json(body)
            .send()
            .await
            .unwrap()
    }
    /// GETs `path`.
    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client
            .get(format!("{}{path}", self.base))
            .send()
            .await
            .unwrap()
    }
    /// Stops the server and waits for it.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.unwrap().unwrap();
        }
    }
}

/// `path` with each `{name}` segment replaced by its documented example (the `parameters` of
/// the document's operation object `op`), so a templated route can be called.
pub fn fill_path(path: &str, op: &Value) -> String {
    let mut p = path.to_string();
    for q in op["parameters"].as_array().into_iter().flatten() {
        if q["in"] == "path" {
            let name = q["name"].as_str().unwrap();
            let example = q["example"].as_str().unwrap();
            p = p.replace(&format!("{{{name}}}"), example);
        }
    }
    p
}

/// The test JPEG (512 x 384 RGB).
pub fn home_jpg() -> Vec<u8> {
    std::fs::read(crate::testdata::data("images/home.jpg")).unwrap()
}

/// `{"data": base64(bytes)}`.
pub fn data(bytes: &[u8]) -> Value {
    json!({"data": B64.encode(bytes)})
}

/// `{"raw": ..., width, height, channels}` of `samples`.
pub fn raw(w: usize, h: usize, c: usize, samples: &[f32]) -> Value {
    let bytes: Vec<u8> = samples.iter().flat_map(|v| v.to_le_bytes()).collect();
    json!({"raw": B64.encode(bytes), "width": w, "height": h, "channels": c})
}

/// Encodes a `DynamicImage` as PNG.
pub fn png(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

/// Decodes an output image object's samples as f32 (any encoding), with (w, h, c).
pub fn decode_output(v: &Value) -> (usize, usize, usize, Vec<f32>) {
    let (w, h, c) = (
        v["width"].as_u64().unwrap() as usize,
        v["height"].as_u64().unwrap() as usize,
        v["channels"].as_u64().unwrap() as usize,
    );
    let bytes = B64.decode(v["data"].as_str().unwrap()).unwrap();
    let samples = match v["encoding"].as_str().unwrap() {
        "raw" => bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        _ => {
            let img = fovea::http::codec::decode_file(
                "out",
                &bytes,
                fovea::http::codec::DecodeLimits {
                    max_pixels: 1 << 30,
                },
            )
            .unwrap();
            assert_eq!((img.width(), img.height(), img.channels()), (w, h, c));
            img.into_vec()
        }
    };
    assert_eq!(samples.len(), w * h * c);
    (w, h, c, samples)
}

/// Asserts a problem+json answer with `status`, returning its body.
pub async fn problem(resp: reqwest::Response, status: u16) -> Value {
    assert_eq!(resp.status().as_u16(), status, "status");
    assert_eq!(resp.headers()["content-type"], "application/problem+json");
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["status"], status);
    assert!(body["title"].is_string() && body["detail"].is_string() && body["type"].is_string());
    body
}

/// The names of the fields a problem complains about.
pub fn fields(problem: &Value) -> Vec<String> {
    problem["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["field"].as_str().unwrap().to_string())
        .collect()
}

/// A gray raw image big enough that a large direct convolution takes seconds.
pub fn slow_convolve_body(side: usize, k: usize) -> Value {
    let samples: Vec<f32> = (0..side * side).map(|i| (i % 251) as f32 / 251.0).collect();
    let kernel: Vec<Vec<f32>> = (0..k)
        .map(|i| (0..k).map(|j| ((i * 7 + j * 3) % 11) as f32).collect())
        .collect();
    json!({"image": raw(side, side, 1, &samples), "kernel": kernel, "method": "direct", "encoding": "raw"})
}

/// Polls the pool's busy-worker count until `done(busy)` holds, failing with `what` after `limit`.
pub async fn wait_busy(s: &Server, done: impl Fn(usize) -> bool, limit: Duration, what: &str) {
    let t = std::time::Instant::now();
    while !done(
        s.state
            .pool()
            .stats()
            .busy
            .load(std::sync::atomic::Ordering::Relaxed),
    ) {
        assert!(t.elapsed() < limit, "{what}");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}
