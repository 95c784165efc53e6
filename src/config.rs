//! Command-line flags, each with its environment twin.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::http::ServiceConfig;
use crate::jobs::PoolConfig;

/// Fovea: computer vision over HTTP/JSON.
#[derive(Debug, Parser)]
#[command(name = "fovea", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Start the service.
    Serve(ServeArgs),
    /// Print the OpenAPI document (the committed `api/openapi.json`).
    Openapi,
    /// Drive a running server with concurrent requests and report latencies.
    Loadtest(crate::loadtest::LoadtestArgs),
    /// Probe a local server's `/healthz` (the container's HEALTHCHECK): exit 0 when it answers
    /// 200 within the timeout, 1 otherwise.
    Health(HealthArgs),
}

/// `fovea health` flags.
#[derive(Debug, Args)]
pub struct HealthArgs {
    /// The server's listen address; an unspecified IP (`0.0.0.0`, `::`) is probed on loopback.
    #[arg(long, env = "FOVEA_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Seconds to wait for the answer.
    #[arg(long, default_value_t = 2.0, value_parser = parse_seconds)]
    pub timeout: f64,
}

impl HealthArgs {
    /// The address probed: `addr`, with an unspecified IP replaced by its loopback.
    pub fn target(&self) -> SocketAddr {
        let mut a = self.addr;
        if a.ip().is_unspecified() {
            a.set_ip(match a.ip() {
                std::net::IpAddr::V4(_) => std::net::Ipv4Addr::LOCALHOST.into(),
                std::net::IpAddr::V6(_) => std::net::Ipv6Addr::LOCALHOST.into(),
            });
        }
        a
    }

    /// GETs `/healthz` over a plain TCP connection; `Ok` when the status line says 200.
    pub fn probe(&self) -> Result<(), String> {
        use std::io::{Read, Write};
        let target = self.target();
        let timeout = Duration::from_secs_f64(self.timeout);
        let mut s = std::net::TcpStream::connect_timeout(&target, timeout)
            .map_err(|e| format!("connect {target}: {e}"))?;
        s.set_read_timeout(Some(timeout)).ok();
        s.set_write_timeout(Some(timeout)).ok();
        write!(
            s,
            "GET /healthz HTTP/1.1\r\nHost: {target}\r\nConnection: close\r\n\r\n"
        )
        .map_err(|e| format!("send: {e}"))?;
        let mut head = [0u8; 12];
        s.read_exact(&mut head).map_err(|e| format!("read: {e}"))?;
        if head.starts_with(b"HTTP/1.1 200") || head.starts_with(b"HTTP/1.0 200") {
            Ok(())
        } else {
            Err(format!(
                "{target}/healthz answered {:?}",
                String::from_utf8_lossy(&head)
            ))
        }
    }
}

/// Log line format.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// `fovea serve` flags.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on (the container sets 0.0.0.0:8080).
    #[arg(long, env = "FOVEA_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Serve `/metrics` on this address instead of `--addr` (e.g. `127.0.0.1:9090`, kept off the
    /// public port); the main listener then answers `/metrics` with 404.
    #[arg(long, env = "FOVEA_METRICS_ADDR")]
    pub metrics_addr: Option<SocketAddr>,
    /// Worker threads running kernels (default: number of cores).
    #[arg(long, env = "FOVEA_WORKERS", value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub workers: Option<u16>,
    /// Jobs that may wait beyond the running ones before requests get 503 (default 4 x workers).
    #[arg(long, env = "FOVEA_QUEUE")]
    pub queue: Option<usize>,
    /// Largest accepted request body in bytes (413 beyond).
    #[arg(long, env = "FOVEA_MAX_BODY_BYTES", default_value_t = 128 << 20)]
    pub max_body_bytes: usize,
    /// Largest accepted image in pixels (width x height), checked from the header (413 beyond).
    #[arg(long, env = "FOVEA_MAX_PIXELS", default_value_t = crate::http::DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// Per-request deadline in milliseconds, queue time included (504 beyond).
    #[arg(long, env = "FOVEA_DEADLINE_MS", default_value_t = 30_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub deadline_ms: u64,
    /// Seconds the server keeps accepting and serving after SIGTERM, with `/readyz` at 503,
    /// before it stops accepting and finishes what it holds (load balancers need a probe
    /// period or two to notice). Only when something probed /readyz in the last 60 s (else
    /// nobody is there to notice); Ctrl-C (SIGINT) skips the delay.
    #[arg(long, env = "FOVEA_DRAIN_DELAY", default_value_t = crate::http::DEFAULT_DRAIN_DELAY.as_secs_f64(), value_parser = parse_drain_delay)]
    pub drain_delay: f64,
    /// Connections served at once; more wait in the listen backlog.
    #[arg(long, env = "FOVEA_MAX_CONNECTIONS", default_value_t = 1024, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub max_connections: u32,
    /// Seconds a client has to send a request's headers; also how long an idle keep-alive
    /// connection stays open (slow clients are closed).
    #[arg(long, env = "FOVEA_HEADER_TIMEOUT", default_value_t = 10.0, value_parser = parse_seconds)]
    pub header_timeout: f64,
    /// Seconds a client has to send a request's whole body (408 beyond).
    #[arg(long, env = "FOVEA_BODY_TIMEOUT", default_value_t = 60.0, value_parser = parse_seconds)]
    pub body_timeout: f64,
    /// A file of API keys, one per line (`name key` or `key`): operations then need
    /// `Authorization: Bearer <key>`; health, metrics and the document stay open.
    #[arg(long, env = "FOVEA_API_KEYS")]
    pub api_keys: Option<PathBuf>,
    /// Requests per second per API key (a bucket of max(1, R)); needs --api-keys.
    #[arg(long, env = "FOVEA_RATE_LIMIT", requires = "api_keys", value_parser = parse_rate)]
    pub rate_limit: Option<f64>,
    /// An origin browsers may call from (CORS), repeatable or comma-separated; `*` for any.
    /// Off by default.
    #[arg(long, env = "FOVEA_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origin: Vec<String>,
    /// Largest estimated peak memory of one job (bytes; suffixes K, M, G, T are powers of 1024,
    /// e.g. `2G`): a heavier request gets 422 naming this limit and its estimate.
    #[arg(long, env = "FOVEA_MAX_JOB_BYTES", default_value = "4G", value_parser = parse_bytes)]
    pub max_job_bytes: u64,
    /// Budget of estimated memory over the running jobs (bytes, suffixes as --max-job-bytes): a
    /// job that does not fit waits for running ones, up to shortly before its deadline, then
    /// gets 503 with Retry-After.
    #[arg(long, env = "FOVEA_MAX_MEMORY", default_value = "8G", value_parser = parse_bytes)]
    pub max_memory: u64,
    /// Directory of extra ONNX models (`DIR/<name>.onnx`, optional `DIR/<name>.json` metadata
    /// for `/v1/infer`), served beside the built-in models (a file replaces a built-in of its
    /// name). A model that does not load stops the server at start.
    #[arg(long, env = "FOVEA_MODELS")]
    pub models: Option<PathBuf>,
    /// Log format.
    #[arg(long, env = "FOVEA_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
}

/// A byte count: digits with an optional binary suffix `K`, `M`, `G`, `T` (`KiB`... also read).
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let split = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let n: u64 = num
        .parse()
        .map_err(|_| format!("expected a byte count such as 1073741824 or 1G, got {s:?}"))?;
    let shift = match unit.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 0,
        "K" | "KB" | "KIB" => 10,
        "M" | "MB" | "MIB" => 20,
        "G" | "GB" | "GIB" => 30,
        "T" | "TB" | "TIB" => 40,
        other => return Err(format!("unknown unit {other:?}: use K, M, G or T")),
    };
    n.checked_mul(1 << shift)
        .filter(|&v| v > 0)
        .ok_or_else(|| format!("must be in [1, 2^64) bytes, got {s:?}"))
}

/// `--rate-limit`: requests per second in (0, 1e6].
fn parse_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v > 0.0 && v <= 1e6 {
        Ok(v)
    } else {
        Err(format!(
            "must be in (0, 1000000] requests per second, got {v}"
        ))
    }
}

/// A timeout in seconds, in (0, 3600].
fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v > 0.0 && v <= 3600.0 {
        Ok(v)
    } else {
        Err(format!("must be in (0, 3600] seconds, got {v}"))
    }
}

/// `--drain-delay`: seconds in [0, 3600].
fn parse_drain_delay(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if (0.0..=3600.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be in [0, 3600] seconds, got {v}"))
    }
}

impl ServeArgs {
    /// The service settings these flags describe.
    /// Fails when the API-key file cannot be read or parsed.
    pub fn service_config(&self) -> Result<ServiceConfig, String> {
        let workers = self
            .workers
            .map(usize::from)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
        let keys = match &self.api_keys {
            None => None,
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| format!("--api-keys {}: {e}", p.display()))?;
                Some(
                    crate::http::access::parse_keys(&text)
                        .map_err(|e| format!("--api-keys {}: {e}", p.display()))?,
                )
            }
        };
        Ok(ServiceConfig {
            pool: PoolConfig {
                workers,
                queue: self.queue.unwrap_or(4 * workers),
            },
            max_body_bytes: self.max_body_bytes,
            max_pixels: self.max_pixels,
            deadline: Duration::from_millis(self.deadline_ms),
            drain_delay: Duration::from_secs_f64(self.drain_delay),
            connections: crate::http::serve::ConnectionLimits {
                max_connections: self.max_connections as usize,
                header_read_timeout: Duration::from_secs_f64(self.header_timeout),
                body_read_timeout: Duration::from_secs_f64(self.body_timeout),
            },
            access: crate::http::access::AccessConfig {
                keys,
                rate_limit: self.rate_limit,
                cors_origins: self.cors_origin.clone(),
            },
            max_job_bytes: self.max_job_bytes,
            max_memory: self.max_memory,
            metrics_elsewhere: self.metrics_addr.is_some(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_parse_with_defaults() {
        let cli = Cli::try_parse_from(["fovea", "serve", "--workers", "3"]).unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("serve expected")
        };
        let c = args.service_config().unwrap();
        assert_eq!((c.pool.workers, c.pool.queue), (3, 12));
        assert_eq!(c.deadline, Duration::from_secs(30));
        assert!(Cli::try_parse_from(["fovea", "serve", "--workers", "0"]).is_err());
        assert!(Cli::try_parse_from(["fovea", "serve", "--deadline-ms", "0"]).is_err());
        assert_eq!((c.max_job_bytes, c.max_memory), (4 << 30, 8 << 30));
        assert_eq!(parse_bytes("512M"), Ok(512 << 20));
        assert_eq!(parse_bytes("3000"), Ok(3000));
        assert!(parse_bytes("0").is_err() && parse_bytes("1X").is_err());
    }
}
