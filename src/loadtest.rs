//! `fovea loadtest`: drive a running server and report what its clients would see.
//!
//! What is sent: one operation (`--path`) with a body from `--body FILE`, from `--image FILE`
//! merged with `--params`, or by default the operation's own runnable example from the server's
//! `GET /v1/ops`; or a weighted mix of operations (`--mix FILE`, see [`MixEntry`]).
//!
//! How it is sent:
//! - closed loop (default): `--concurrency` clients, each sending its next request when the
//!   previous one is answered;
//! - open loop (`--rate R`): requests are due at `t0 + i / R` whatever the answers do, at most
//!   `--concurrency` in flight (a due request waits for a slot). Latency is measured from the
//!   **intended** send time, so a server that falls behind shows its queueing in the figures
//!   instead of slowing the client down (coordinated omission).
//!
//! How long: `--requests N` or `--duration SECS` (whichever ends first; `--max-seconds` bounds
//! both), after `--warmup SECS` whose answers are not counted; Ctrl-C (SIGINT) stops sending,
//! awaits what is in flight and reports.
//!
//! The report: throughput, latency p50/p90/p99/p99.9/max, counts per HTTP status (apart: the
//! answers a proxy made, which lack Fovea's `x-request-id`), transport failures by kind (connect refused, reset, timeout, other), bytes sent and received, the
//! server's mean queue/decode/kernel/encode from `Server-Timing` (over 200s), per path when a
//! mix is sent; `--json` prints it as one JSON object on stdout. A live progress line goes to
//! stderr when it is a terminal. The target must be a loopback address unless `--allow-remote`.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use base64::Engine as _;
use clap::Args;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use tokio::sync::{Mutex, Semaphore};

use crate::http::codec::B64;

/// `fovea loadtest` flags.
#[derive(Debug, Args)]
pub struct LoadtestArgs {
    /// Base URL of the server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Operation path (ignored with `--mix`).
    #[arg(long, default_value = "/v1/filter/gaussian")]
    pub path: String,
    /// A file holding the whole JSON body (default: the operation's example from `/v1/ops`).
    #[arg(long, conflicts_with_all = ["image", "mix"])]
    pub body: Option<PathBuf>,
    /// An image file sent as `{"image": {"data": ...}}`, merged with `--params`.
    #[arg(long, conflicts_with = "mix")]
    pub image: Option<PathBuf>,
    /// Other body fields as a JSON object, merged into the `--image` body.
    #[arg(long, default_value = "{}")]
    pub params: String,
    /// Send `--image` as a binary body (the file itself, `Content-Type` from its magic bytes)
    /// with `--params` as query-string fields, instead of base64 in JSON.
    #[arg(long, requires = "image")]
    pub binary: bool,
    /// A JSON file listing weighted operations: `[{"path": ..., "weight": 3, "body": {...} |
    /// "body_file": "FILE" | "image": "FILE", "params": {...}}]`; relative files are read from
    /// the mix file's folder; an entry without a body sends the operation's example.
    #[arg(long)]
    pub mix: Option<PathBuf>,
    /// Requests in flight at most.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub concurrency: u32,
    /// Requests in all (after the warm-up).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    pub requests: Option<u64>,
    /// Seconds of measured load (after the warm-up); default 100 requests when neither this
    /// nor `--requests` is given.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seconds of load sent first and not counted.
    #[arg(long, default_value_t = 0.0)]
    pub warmup: f64,
    /// Open loop: requests per second, latency from each request's intended send time.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Seconds a request may take before it counts as a timeout.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
    /// Stop sending after this many seconds whatever else says.
    #[arg(long, default_value_t = 3600)]
    pub max_seconds: u64,
    /// Ask for the binary answer of the main image (`Accept: image/png`).
    #[arg(long)]
    pub accept_png: bool,
    /// Send this `Accept` header (e.g. `image/x-portable-anymap` for an uncompressed binary
    /// answer); overrides `--accept-png`.
    #[arg(long)]
    pub accept: Option<String>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Allow a non-loopback target.
    #[arg(long)]
    pub allow_remote: bool,
}

/// One line of a `--mix` file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixEntry {
    /// Operation path, e.g. `/v1/stereo/disparity`.
    pub path: String,
    /// Relative frequency (default 1).
    #[serde(default = "one")]
    pub weight: f64,
    /// The whole JSON body.
    pub body: Option<Value>,
    /// A file holding the whole JSON body.
    pub body_file: Option<PathBuf>,
    /// An image file sent as `image`, merged with `params`.
    pub image: Option<PathBuf>,
    /// Other fields merged into the `image` body.
    pub params: Option<Map<String, Value>>,
}

fn one() -> f64 {
    1.0
}

/// A request ready to send, any number of times.
#[derive(Debug, Clone)]
struct Target {
    path: String,
    url: String,
    body: bytes::Bytes,
    content_type: &'static str,
    weight: f64,
}

/// Why a request got no HTTP answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
enum Failure {
    Connect,
    Reset,
    Timeout,
    Other,
}

fn classify(e: &reqwest::Error) -> Failure {
    if e.is_timeout() {
        return Failure::Timeout;
    }
    if e.is_connect() {
        return Failure::Connect;
    }
    let mut msg = e.to_string();
    let mut src = std::error::Error::source(e);
    while let Some(s) = src {
        msg.push_str(&s.to_string());
        src = s.source();
    }
    let msg = msg.to_ascii_lowercase();
    if msg.contains("reset") || msg.contains("closed") || msg.contains("broken pipe") {
        Failure::Reset
    } else {
        Failure::Other
    }
}

/// Counts of one path (or of everything).
#[derive(Debug, Default, Clone)]
struct Tally {
    latencies: Vec<f64>,
    statuses: BTreeMap<u16, u64>,
    /// Answers without Fovea's `x-request-id`: made by a proxy or load balancer on the way.
    proxy_statuses: BTreeMap<u16, u64>,
    failures: BTreeMap<Failure, u64>,
    bytes_sent: u64,
    bytes_received: u64,
    phases: [f64; 4],
    timed: u64,
}

impl Tally {
    fn sent(&self) -> u64 {
        self.statuses.values().sum::<u64>()
            + self.proxy_statuses.values().sum::<u64>()
            + self.failures.values().sum::<u64>()
    }
}

/// The outcome of one request.
struct Outcome {
    latency_ms: f64,
    /// The status, and whether Fovea made the answer (it carries `x-request-id`).
    status: Result<(u16, bool), Failure>,
    sent: u64,
    received: u64,
    timing: Option<[f64; 4]>,
}

/// Parses `queue;dur=1.0, decode;dur=...` into [queue, decode, kernel, encode].
pub fn parse_server_timing(v: &str) -> Option<[f64; 4]> {
    let mut out = [f64::NAN; 4];
    for part in v.split(',') {
        let mut it = part.trim().split(';');
        let name = it.next()?.trim();
        let dur = it
            .find_map(|p| p.trim().strip_prefix("dur="))
            .and_then(|d| d.parse::<f64>().ok());
        let idx = match name {
            "queue" => 0,
            "decode" => 1,
            "kernel" => 2,
            "encode" => 3,
            _ => continue,
        };
        out[idx] = dur?;
    }
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// The media type of an image file, from its magic bytes (PNG, JPEG, PFM, else PNM).
pub fn image_media_type(bytes: &[u8]) -> &'static str {
    if bytes.starts_with(b"\x89PNG") {
        "image/png"
    } else if bytes.starts_with(&[0xff, 0xd8]) {
        "image/jpeg"
    } else if bytes.starts_with(b"Pf") || bytes.starts_with(b"PF") {
        "image/x-pfm"
    } else {
        "image/x-portable-anymap"
    }
}

/// Percent-encodes a query component (everything but unreserved characters).
fn query_component(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// The query string of a binary body: each field of `params`, strings verbatim, other values
/// as JSON text.
pub fn binary_query(params: &Map<String, Value>) -> String {
    params
        .iter()
        .map(|(k, v)| {
            let v = match v {
                Value::String(s) => s.clone(),
                v => v.to_string(),
            };
            format!("{}={}", query_component(k), query_component(&v))
        })
        .collect::<Vec<_>>()
        .join("&")
}

fn image_body(image: &Path, params: Map<String, Value>) -> Result<Vec<u8>, String> {
    let bytes = std::fs::read(image).map_err(|e| format!("{}: {e}", image.display()))?;
    let mut body = params;
    body.insert("image".into(), json!({"data": B64.encode(bytes)}));
    serde_json::to_vec(&body).map_err(|e| e.to_string())
}

/// The examples of `GET /v1/ops` by path (a template such as `/v1/infer/{model}`): the path
/// the example runs at (`example_path`, its parameters filled in) and its body.
async fn examples(
    client: &reqwest::Client,
    base: &str,
) -> Result<BTreeMap<String, (String, Value)>, String> {
    let url = format!("{base}/v1/ops");
    let ops: Value = client
        .get(&url)
        .send()
        .await
        .map_err(|e| format!("GET {url}: {e}"))?
        .json()
        .await
        .map_err(|e| format!("GET {url}: {e}"))?;
    Ok(ops["operations"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|o| {
            let path = o["path"].as_str()?.to_string();
            let at = o["example_path"].as_str().unwrap_or(&path).to_string();
            Some((path, (at, o["example"].clone())))
        })
        .collect())
}

/// Whether a request path is an instance of an operation's path template: the same segments,
/// where a `{name}` segment matches any one non-empty segment.
fn matches_template(template: &str, path: &str) -> bool {
    let (t, p): (Vec<&str>, Vec<&str>) = (template.split('/').collect(), path.split('/').collect());
    t.len() == p.len()
        && t.iter().zip(&p).all(|(t, p)| {
            t == p || (t.starts_with('{') && t.ends_with('}') && !p.is_empty() && !p.contains('{'))
        })
}

/// The example for `path` from `/v1/ops`: the path to send it to (a template's own example
/// path, or `path` itself when it names its parameters) and the body.
fn example_for(ops: &BTreeMap<String, (String, Value)>, path: &str) -> Option<(String, Value)> {
    if let Some((at, body)) = ops.get(path) {
        return Some((at.clone(), body.clone()));
    }
    ops.iter()
        .find(|(template, _)| matches_template(template, path))
        .map(|(_, (_, body))| (path.to_string(), body.clone()))
}

async fn targets(args: &LoadtestArgs, client: &reqwest::Client) -> Result<Vec<Target>, String> {
    let base = args.url.trim_end_matches('/').to_string();
    let mut examples_cache: Option<BTreeMap<String, (String, Value)>> = None;
    let mut example = async |path: &str| -> Result<(String, Vec<u8>), String> {
        if examples_cache.is_none() {
            examples_cache = Some(examples(client, &base).await?);
        }
        let (at, ex) = examples_cache
            .as_ref()
            .and_then(|m| example_for(m, path))
            .ok_or_else(|| {
                format!("{path}: no such operation in {base}/v1/ops (and no body given)")
            })?;
        Ok((at, serde_json::to_vec(&ex).map_err(|e| e.to_string())?))
    };
    let target = |path: &str, body: Vec<u8>, weight: f64| Target {
        path: path.to_string(),
        url: format!("{base}{path}"),
        body: body.into(),
        content_type: "application/json",
        weight,
    };
    let Some(mix) = &args.mix else {
        let params: Map<String, Value> = serde_json::from_str(&args.params)
            .map_err(|e| format!("--params: not a JSON object: {e}"))?;
        if let (true, Some(img)) = (args.binary, &args.image) {
            let file = std::fs::read(img).map_err(|e| format!("--image {}: {e}", img.display()))?;
            let query = binary_query(&params);
            let sep = if query.is_empty() { "" } else { "?" };
            return Ok(vec![Target {
                path: args.path.clone(),
                url: format!("{base}{}{sep}{query}", args.path),
                content_type: image_media_type(&file),
                body: file.into(),
                weight: 1.0,
            }]);
        }
        let (path, body) = match (&args.body, &args.image) {
            (Some(p), _) => (
                args.path.clone(),
                std::fs::read(p).map_err(|e| format!("--body {}: {e}", p.display()))?,
            ),
            (None, Some(img)) => (
                args.path.clone(),
                image_body(img, params).map_err(|e| format!("--image {e}"))?,
            ),
            (None, None) => example(&args.path).await?,
        };
        return Ok(vec![target(&path, body, 1.0)]);
    };
    let text = std::fs::read_to_string(mix).map_err(|e| format!("--mix {}: {e}", mix.display()))?;
    let entries: Vec<MixEntry> =
        serde_json::from_str(&text).map_err(|e| format!("--mix {}: {e}", mix.display()))?;
    if entries.is_empty() {
        return Err(format!("--mix {}: no entries", mix.display()));
    }
    let dir = mix.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, e) in entries.into_iter().enumerate() {
        let at = format!("--mix entry {i} ({})", e.path);
        if !(e.weight.is_finite() && e.weight > 0.0) {
            return Err(format!("{at}: weight must be > 0"));
        }
        let (path, body) = match (e.body, e.body_file, e.image) {
            (Some(b), None, None) => (e.path, serde_json::to_vec(&b).map_err(|e| e.to_string())?),
            (None, Some(f), None) => {
                let f = dir.join(f);
                let body =
                    std::fs::read(&f).map_err(|err| format!("{at}: {}: {err}", f.display()))?;
                (e.path, body)
            }
            (None, None, Some(img)) => {
                let body = image_body(&dir.join(img), e.params.unwrap_or_default())
                    .map_err(|err| format!("{at}: {err}"))?;
                (e.path, body)
            }
            (None, None, None) => example(&e.path).await?,
            _ => return Err(format!("{at}: give at most one of body, body_file, image")),
        };
        out.push(target(&path, body, e.weight));
    }
    Ok(out)
}

fn check_target(url: &str, allow_remote: bool) -> Result<(), String> {
    let parsed = reqwest::Url::parse(url).map_err(|e| format!("--url {url}: {e}"))?;
    let host = parsed
        .host_str()
        .unwrap_or_default()
        .trim_matches(['[', ']'])
        .to_string();
    let loopback = host == "localhost" || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback());
    if !loopback && !allow_remote {
        return Err(format!(
            "--url {url} is not a loopback address; pass --allow-remote to target it"
        ));
    }
    Ok(())
}

/// Picks target indices in proportion to their weights, deterministically (the i-th request
/// goes where a smooth weighted round-robin sends it), so short runs hold the mix exactly.
struct Picker {
    weights: Vec<f64>,
    credit: Vec<f64>,
}

impl Picker {
    fn new(targets: &[Target]) -> Self {
        Self {
            weights: targets.iter().map(|t| t.weight).collect(),
            credit: vec![0.0; targets.len()],
        }
    }
    fn next(&mut self) -> usize {
        let total: f64 = self.weights.iter().sum();
        for (c, w) in self.credit.iter_mut().zip(&self.weights) {
            *c += w;
        }
        let best = (0..self.credit.len())
            .max_by(|&a, &b| self.credit[a].total_cmp(&self.credit[b]).then(b.cmp(&a)))
            .unwrap_or(0);
        self.credit[best] -= total;
        best
    }
}

async fn send(
    client: &reqwest::Client,
    t: &Target,
    accept: Option<&str>,
    intended: Instant,
) -> Outcome {
    let mut req = client
        .post(&t.url)
        .header("content-type", t.content_type)
        .body(t.body.clone());
    if let Some(accept) = accept {
        req = req.header("accept", accept);
    }
    let sent = t.body.len() as u64;
    let res = req.send().await;
    let (status, received, timing) = match res {
        Ok(resp) => {
            let timing = resp
                .headers()
                .get("server-timing")
                .and_then(|v| v.to_str().ok())
                .and_then(parse_server_timing);
            let status = resp.status().as_u16();
            let ours = resp.headers().contains_key("x-request-id");
            match resp.bytes().await {
                Ok(b) => (Ok((status, ours)), b.len() as u64, timing),
                Err(e) => (Err(classify(&e)), 0, None),
            }
        }
        Err(e) => (Err(classify(&e)), 0, None),
    };
    Outcome {
        latency_ms: intended.elapsed().as_secs_f64() * 1e3,
        status,
        sent,
        received,
        timing,
    }
}

/// Shared run state.
struct Run {
    targets: Vec<Target>,
    picker: std::sync::Mutex<Picker>,
    /// Per target, then the whole.
    tallies: Mutex<(Vec<Tally>, Tally)>,
    /// Requests started in the measured window.
    started: AtomicU64,
    measure_from: Instant,
    stop_at: Instant,
    limit: Option<u64>,
    done: AtomicBool,
}

impl Run {
    /// The next target to send, or `None` when the run is over. Whether it counts is decided
    /// by when it was due.
    fn next(&self, due: Instant) -> Option<(usize, bool)> {
        if self.done.load(Ordering::Relaxed) || due >= self.stop_at {
            return None;
        }
        let measured = due >= self.measure_from;
        if measured {
            let n = self.started.fetch_add(1, Ordering::Relaxed);
            if self.limit.is_some_and(|l| n >= l) {
                self.done.store(true, Ordering::Relaxed);
                return None;
            }
        }
        let i = self.picker.lock().map(|mut p| p.next()).unwrap_or(0);
        Some((i, measured))
    }

    async fn record(&self, i: usize, o: Outcome) {
        let mut g = self.tallies.lock().await;
        let (per, all) = &mut *g;
        for t in [&mut per[i], all] {
            t.latencies.push(o.latency_ms);
            match o.status {
                Ok((s, true)) => *t.statuses.entry(s).or_default() += 1,
                Ok((s, false)) => *t.proxy_statuses.entry(s).or_default() += 1,
                Err(f) => *t.failures.entry(f).or_default() += 1,
            }
            t.bytes_sent += o.sent;
            t.bytes_received += o.received;
            if let (Some(p), Ok((200, true))) = (o.timing, o.status) {
                for (acc, v) in t.phases.iter_mut().zip(p) {
                    *acc += v;
                }
                t.timed += 1;
            }
        }
    }
}

fn counts(m: &BTreeMap<u16, u64>) -> Value {
    m.iter()
        .map(|(k, v)| (k.to_string(), json!(v)))
        .collect::<Map<_, _>>()
        .into()
}

/// The report of one tally, as printed by `--json`: `answered` counts Fovea's answers
/// (`statuses`), `proxy_statuses` the answers a proxy made instead, `failed` the requests
/// that got no answer (`failures` by kind).
fn report(t: &Tally, wall: f64) -> Value {
    let mut l = t.latencies.clone();
    l.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        if l.is_empty() {
            Value::Null
        } else {
            json!(l[((l.len() as f64 - 1.0) * p).round() as usize])
        }
    };
    let phases = (t.timed > 0).then(|| {
        let m = t.phases.map(|v| v / t.timed as f64);
        json!({"queue": m[0], "decode": m[1], "kernel": m[2], "encode": m[3]})
    });
    json!({
        "sent": t.sent(),
        "answered": t.statuses.values().sum::<u64>(),
        "failed": t.failures.values().sum::<u64>(),
        "statuses": counts(&t.statuses),
        "proxy_statuses": counts(&t.proxy_statuses),
        "failures": serde_json::to_value(&t.failures).unwrap_or_default(),
        "throughput_rps": t.sent() as f64 / wall.max(1e-9),
        "latency_ms": {"p50": pct(0.5), "p90": pct(0.9), "p99": pct(0.99), "p99.9": pct(0.999), "max": pct(1.0)},
        "bytes": {"sent": t.bytes_sent, "received": t.bytes_received},
        "server_mean_ms": phases,
    })
}

fn print_text(r: &Value, indent: &str) {
    let f = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.2}"));
    println!(
        "{indent}requests: {} sent, {} answered, {} failed {}; {:.1} req/s",
        r["sent"],
        r["answered"],
        r["failed"],
        r["failures"],
        r["throughput_rps"].as_f64().unwrap_or(0.0)
    );
    println!("{indent}status: {}", r["statuses"]);
    if r["proxy_statuses"]
        .as_object()
        .is_some_and(|m| !m.is_empty())
    {
        println!(
            "{indent}answered by a proxy (no x-request-id): {}",
            r["proxy_statuses"]
        );
    }
    let l = &r["latency_ms"];
    println!(
        "{indent}latency ms: p50 {}  p90 {}  p99 {}  p99.9 {}  max {}",
        f(&l["p50"]),
        f(&l["p90"]),
        f(&l["p99"]),
        f(&l["p99.9"]),
        f(&l["max"])
    );
    println!(
        "{indent}bytes: {} sent, {} received",
        r["bytes"]["sent"], r["bytes"]["received"]
    );
    let m = &r["server_mean_ms"];
    if !m.is_null() {
        println!(
            "{indent}server mean ms (200s): queue {}  decode {}  kernel {}  encode {}",
            f(&m["queue"]),
            f(&m["decode"]),
            f(&m["kernel"]),
            f(&m["encode"])
        );
    }
}

fn validate(args: &LoadtestArgs) -> Result<(), String> {
    check_target(&args.url, args.allow_remote)?;
    for (name, v) in [
        ("--duration", args.duration),
        ("--rate", args.rate),
        ("--warmup", Some(args.warmup)),
        ("--timeout", Some(args.timeout)),
    ] {
        if let Some(v) = v
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(format!("{name} must be a number >= 0, got {v}"));
        }
    }
    if args.rate.is_some_and(|r| r <= 0.0) {
        return Err("--rate must be > 0".into());
    }
    if args.timeout <= 0.0 {
        return Err("--timeout must be > 0".into());
    }
    Ok(())
}

/// Runs the load test and prints its report.
pub async fn run(args: LoadtestArgs) -> ExitCode {
    match run_inner(args).await {
        Ok(code) => code,
        Err(e) => {
            eprintln!("fovea loadtest: {e}");
            ExitCode::from(2)
        }
    }
}

async fn run_inner(args: LoadtestArgs) -> Result<ExitCode, String> {
    validate(&args)?;
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs_f64(args.timeout))
        .build()
        .map_err(|e| e.to_string())?;
    let targets = targets(&args, &client).await?;
    let limit = match (args.requests, args.duration) {
        (None, None) => Some(100),
        (r, _) => r,
    };
    let now = Instant::now();
    let measure_from = now + Duration::from_secs_f64(args.warmup);
    let mut stop_at = now + Duration::from_secs(args.max_seconds);
    if let Some(d) = args.duration {
        stop_at = stop_at.min(measure_from + Duration::from_secs_f64(d));
    }
    let n = targets.len();
    let run = Arc::new(Run {
        picker: std::sync::Mutex::new(Picker::new(&targets)),
        targets,
        tallies: Mutex::new((vec![Tally::default(); n], Tally::default())),
        started: AtomicU64::new(0),
        measure_from,
        stop_at,
        limit,
        done: AtomicBool::new(false),
    });
    let progress = std::io::stderr().is_terminal().then(|| {
        let run = run.clone();
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_secs(1)).await;
                let g = run.tallies.lock().await;
                let t = &g.1;
                eprint!(
                    "\r{:>6.1} s  {} answered  {} failed  {:?}   ",
                    run.measure_from.elapsed().as_secs_f64().max(0.0),
                    t.statuses.values().sum::<u64>(),
                    t.failures.values().sum::<u64>(),
                    t.statuses
                );
            }
        })
    });
    // Ctrl-C (SIGINT) ends the run early: nothing more is sent, what is in flight is awaited
    // and the report covers what was measured (scripts stop a run of unknown length this way).
    let interrupt = {
        let run = run.clone();
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                run.done.store(true, Ordering::Relaxed);
            }
        })
    };
    let accept: Option<std::sync::Arc<str>> = match (&args.accept, args.accept_png) {
        (Some(a), _) => Some(a.as_str().into()),
        (None, true) => Some("image/png".into()),
        (None, false) => None,
    };
    let mut tasks = Vec::new();
    if let Some(rate) = args.rate {
        // Open loop: a dispatcher releases requests at their due times.
        let slots = Arc::new(Semaphore::new(args.concurrency as usize));
        let period = Duration::from_secs_f64(1.0 / rate);
        let mut due = Instant::now();
        while let Some((i, measured)) = run.next(due) {
            tokio::time::sleep_until(due.into()).await;
            let permit = slots
                .clone()
                .acquire_owned()
                .await
                .map_err(|e| e.to_string())?;
            let (run, client, accept) = (run.clone(), client.clone(), accept.clone());
            tasks.push(tokio::spawn(async move {
                let o = send(&client, &run.targets[i], accept.as_deref(), due).await;
                if measured {
                    run.record(i, o).await;
                }
                drop(permit);
            }));
            due += period;
        }
    } else {
        for _ in 0..args.concurrency {
            let (run, client, accept) = (run.clone(), client.clone(), accept.clone());
            tasks.push(tokio::spawn(async move {
                loop {
                    let t = Instant::now();
                    let Some((i, measured)) = run.next(t) else {
                        break;
                    };
                    let o = send(&client, &run.targets[i], accept.as_deref(), t).await;
                    if measured {
                        run.record(i, o).await;
                    }
                }
            }));
        }
    }
    for t in tasks {
        let _ = t.await;
    }
    interrupt.abort();
    if let Some(p) = progress {
        p.abort();
        eprintln!();
    }
    let wall = run.measure_from.elapsed().as_secs_f64();
    let g = run.tallies.lock().await;
    let (per, all) = &*g;
    let mut out = report(all, wall);
    if run.targets.len() > 1 {
        out["paths"] = run
            .targets
            .iter()
            .zip(per)
            .map(|(t, tally)| (t.path.clone(), report(tally, wall)))
            .collect::<Map<_, _>>()
            .into();
    }
    out["wall_s"] = json!(wall);
    out["mode"] = json!(match args.rate {
        Some(r) => format!(
            "open loop at {r} req/s, at most {} in flight",
            args.concurrency
        ),
        None => format!("closed loop, concurrency {}", args.concurrency),
    });
    if args.json {
        println!("{out}");
    } else {
        println!("{} over {wall:.2} s", out["mode"].as_str().unwrap_or(""));
        print_text(&out, "");
        if let Some(paths) = out["paths"].as_object() {
            for (p, r) in paths {
                println!("{p}:");
                print_text(r, "  ");
            }
        }
    }
    let answered = all.statuses.values().sum::<u64>();
    Ok(
        if answered > 0 && all.failures.is_empty() && all.proxy_statuses.is_empty() {
            ExitCode::SUCCESS
        } else {
            ExitCode::FAILURE
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn server_timing_parses() {
        let p =
            parse_server_timing("queue;dur=0.1, decode;dur=3.2, kernel;dur=11.0, encode;dur=2.5")
                .unwrap();
        assert_eq!(p, [0.1, 3.2, 11.0, 2.5]);
        assert!(parse_server_timing("queue;dur=0.1").is_none());
    }

    #[test]
    fn templated_paths_take_their_example_path() {
        let ops: BTreeMap<String, (String, Value)> = [
            (
                "/v1/filter/gaussian".to_string(),
                ("/v1/filter/gaussian".to_string(), json!({"sigma": 1})),
            ),
            (
                "/v1/infer/{model}".to_string(),
                ("/v1/infer/digits".to_string(), json!({"k": 3})),
            ),
        ]
        .into();
        let at = |p: &str| example_for(&ops, p).map(|(a, b)| (a, b.to_string()));
        assert_eq!(
            at("/v1/filter/gaussian"),
            Some(("/v1/filter/gaussian".into(), r#"{"sigma":1}"#.into()))
        );
        assert_eq!(
            at("/v1/infer/{model}"),
            Some(("/v1/infer/digits".into(), r#"{"k":3}"#.into()))
        );
        assert_eq!(
            at("/v1/infer/mine"),
            Some(("/v1/infer/mine".into(), r#"{"k":3}"#.into()))
        );
        assert_eq!(at("/v1/infer/mine/extra"), None);
        assert_eq!(at("/v1/infer/"), None);
        assert_eq!(at("/v1/filter/median"), None);
    }

    #[test]
    fn only_loopback_without_flag() {
        assert!(check_target("http://127.0.0.1:8080", false).is_ok());
        assert!(check_target("http://[::1]:8080", false).is_ok());
        assert!(check_target("http://localhost:1", false).is_ok());
        assert!(check_target("http://10.0.0.1:8080", false).is_err());
        assert!(check_target("http://10.0.0.1:8080", true).is_ok());
    }

    #[test]
    fn the_picker_holds_the_mix_exactly() {
        let t = |w: f64| Target {
            path: String::new(),
            url: String::new(),
            body: bytes::Bytes::new(),
            content_type: "application/json",
            weight: w,
        };
        let mut p = Picker::new(&[t(3.0), t(1.0), t(0.5)]);
        let mut counts = [0; 3];
        for _ in 0..90 {
            counts[p.next()] += 1;
        }
        assert_eq!(counts, [60, 20, 10]);
    }

    #[test]
    fn binary_queries_are_encoded() {
        let p: Map<String, Value> = serde_json::from_value(
            json!({"sigma": 2.5, "padding": "reflect", "k": [1, 2], "s": "a b&"}),
        )
        .unwrap();
        let q = binary_query(&p);
        let mut parts: Vec<&str> = q.split('&').collect();
        parts.sort_unstable();
        assert_eq!(
            parts,
            [
                "k=%5B1%2C2%5D",
                "padding=reflect",
                "s=a%20b%26",
                "sigma=2.5"
            ]
        );
        assert_eq!(image_media_type(b"\x89PNG\r\n"), "image/png");
        assert_eq!(image_media_type(&[0xff, 0xd8, 0xff]), "image/jpeg");
        assert_eq!(image_media_type(b"Pf\n1 1\n-1\n"), "image/x-pfm");
        assert_eq!(
            image_media_type(b"P6\n1 1\n255\n"),
            "image/x-portable-anymap"
        );
    }

    #[test]
    fn percentiles_and_counts_are_reported() {
        let mut t = Tally {
            latencies: (1..=1000).map(f64::from).collect(),
            ..Tally::default()
        };
        t.statuses.insert(200, 998);
        t.failures.insert(Failure::Reset, 2);
        let r = report(&t, 2.0);
        assert_eq!(r["sent"], 1000);
        assert_eq!(r["failed"], 2);
        assert_eq!(r["failures"]["reset"], 2);
        assert_eq!(r["latency_ms"]["p50"], 501.0);
        assert_eq!(r["latency_ms"]["p99.9"], 999.0);
        assert_eq!(r["latency_ms"]["max"], 1000.0);
        assert_eq!(r["throughput_rps"], 500.0);
    }
}
