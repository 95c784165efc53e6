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
    /// Directory of extra ONNX models (`DIR/<name>.onnx`, optional `DIR/<name>.json` metadata
    /// for `/v1/infer`), served beside the built-in models (a file replaces a built-in of its
    /// name). A model that does not load stops the server at start.
    #[arg(long, env = "FOVEA_MODELS")]
    pub models: Option<PathBuf>,
    /// Log format.
    #[arg(long, env = "FOVEA_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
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
    }
}
