//! `fovea loadtest`: drive a running server with concurrent requests.
//!
//! Sends `--requests` requests (bounded, and stopped after `--max-seconds`) with `--concurrency`
//! in flight to one operation, then prints the status counts, throughput, latency percentiles and
//! the server's own `Server-Timing` phases (mean queue / decode / kernel / encode). The target
//! must be a loopback address unless `--allow-remote` is given.

use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use base64::Engine as _;
use clap::Args;
use tokio::sync::Mutex;

use crate::http::codec::B64;

/// `fovea loadtest` flags.
#[derive(Debug, Args)]
pub struct LoadtestArgs {
    /// Base URL of the server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Operation path.
    #[arg(long, default_value = "/v1/filter/gaussian")]
    pub path: String,
    /// A file holding the whole JSON body.
    #[arg(long, conflicts_with = "image")]
    pub body: Option<PathBuf>,
    /// An image file sent as `{"image": {"data": ...}}`, merged with `--params`.
    #[arg(long)]
    pub image: Option<PathBuf>,
    /// Other body fields as a JSON object.
    #[arg(long, default_value = r#"{"sigma": 3.0}"#)]
    pub params: String,
    /// Requests in flight at once.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub concurrency: u32,
    /// Requests in all.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub requests: u64,
    /// Stop sending after this many seconds.
    #[arg(long, default_value_t = 60)]
    pub max_seconds: u64,
    /// Ask for the binary PNG answer (`Accept: image/png`).
    #[arg(long)]
    pub accept_png: bool,
    /// Allow a non-loopback target.
    #[arg(long)]
    pub allow_remote: bool,
}

#[derive(Default)]
struct Tally {
    latencies: Vec<f64>,
    statuses: std::collections::BTreeMap<u16, u64>,
    errors: u64,
    phases: [f64; 4],
    timed: u64,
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

fn build_body(args: &LoadtestArgs) -> Result<Vec<u8>, String> {
    if let Some(p) = &args.body {
        return std::fs::read(p).map_err(|e| format!("--body {}: {e}", p.display()));
    }
    let mut params: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&args.params)
        .map_err(|e| format!("--params: not a JSON object: {e}"))?;
    let image = match &args.image {
        Some(p) => std::fs::read(p).map_err(|e| format!("--image {}: {e}", p.display()))?,
        None => return Err("give --body FILE or --image FILE".into()),
    };
    params.insert(
        "image".into(),
        serde_json::json!({"data": B64.encode(image)}),
    );
    serde_json::to_vec(&params).map_err(|e| e.to_string())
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

/// Runs the load test and prints its report.
pub async fn run(args: LoadtestArgs) -> ExitCode {
    if let Err(e) = check_target(&args.url, args.allow_remote) {
        eprintln!("fovea loadtest: {e}");
        return ExitCode::from(2);
    }
    let body = match build_body(&args) {
        Ok(b) => bytes::Bytes::from(b),
        Err(e) => {
            eprintln!("fovea loadtest: {e}");
            return ExitCode::from(2);
        }
    };
    let client = reqwest::Client::new();
    let url = format!("{}{}", args.url.trim_end_matches('/'), args.path);
    let tally = Arc::new(Mutex::new(Tally::default()));
    let next = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let started = Instant::now();
    let stop_at = started + Duration::from_secs(args.max_seconds);
    let mut tasks = Vec::new();
    for _ in 0..args.concurrency {
        let (client, url, body, tally, next) = (
            client.clone(),
            url.clone(),
            body.clone(),
            tally.clone(),
            next.clone(),
        );
        let (total, accept_png) = (args.requests, args.accept_png);
        tasks.push(tokio::spawn(async move {
            while next.fetch_add(1, std::sync::atomic::Ordering::Relaxed) < total
                && Instant::now() < stop_at
            {
                let t = Instant::now();
                let mut req = client
                    .post(&url)
                    .header("content-type", "application/json")
                    .body(body.clone());
                if accept_png {
                    req = req.header("accept", "image/png");
                }
                let res = req.send().await;
                let mut g = tally.lock().await;
                match res {
                    Ok(resp) => {
                        let timing = resp
                            .headers()
                            .get("server-timing")
                            .and_then(|v| v.to_str().ok())
                            .and_then(parse_server_timing);
                        let status = resp.status().as_u16();
                        let ok = resp.bytes().await.is_ok();
                        g.latencies.push(t.elapsed().as_secs_f64() * 1e3);
                        *g.statuses.entry(status).or_default() += 1;
                        if !ok {
                            g.errors += 1;
                        }
                        if let (Some(p), 200) = (timing, status) {
                            for (acc, v) in g.phases.iter_mut().zip(p) {
                                *acc += v;
                            }
                            g.timed += 1;
                        }
                    }
                    Err(_) => g.errors += 1,
                }
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let wall = started.elapsed().as_secs_f64();
    let mut g = tally.lock().await;
    g.latencies.sort_by(f64::total_cmp);
    let n = g.latencies.len();
    let pct = |p: f64| {
        if n == 0 {
            f64::NAN
        } else {
            g.latencies[((n as f64 - 1.0) * p).round() as usize]
        }
    };
    println!(
        "requests: {n} in {wall:.2} s ({:.1} req/s), transport errors: {}",
        n as f64 / wall,
        g.errors
    );
    println!("status: {:?}", g.statuses);
    println!(
        "latency ms: p50 {:.2}  p90 {:.2}  p99 {:.2}  max {:.2}",
        pct(0.5),
        pct(0.9),
        pct(0.99),
        pct(1.0)
    );
    if g.timed > 0 {
        let m = g.phases.map(|v| v / g.timed as f64);
        println!(
            "server mean ms (200s): queue {:.2}  decode {:.2}  kernel {:.2}  encode {:.2}",
            m[0], m[1], m[2], m[3]
        );
    }
    if n > 0 && g.errors == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn server_timing_parses() {
        let p =
            parse_server_timing("queue;dur=0.1, decode;dur=3.2, kernel;dur=11.0, encode;dur=2.5")
                .unwrap();
        assert_eq!(p, [0.1, 3.2, 11.0, 2.5]);
        assert!(parse_server_timing("queue;dur=0.1").is_none());
    }

    #[test]
    fn only_loopback_without_flag() {
        assert!(check_target("http://127.0.0.1:8080", false).is_ok());
        assert!(check_target("http://[::1]:8080", false).is_ok());
        assert!(check_target("http://localhost:1", false).is_ok());
        assert!(check_target("http://10.0.0.1:8080", false).is_err());
        assert!(check_target("http://10.0.0.1:8080", true).is_ok());
    }
}
