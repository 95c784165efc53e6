//! Prometheus metrics, all prefixed `fovea_`.
//!
//! - `fovea_http_requests_total{route, method, status}`: answers by route and status.
//! - `fovea_http_request_duration_seconds{route}`: latency histogram per route.
//! - `fovea_jobs_queue_depth`, `fovea_jobs_busy_workers`, `fovea_jobs_workers`: the pool now.
//! - `fovea_jobs_{completed,rejected,timed_out,panicked}_total`: the pool's history.
//! - `fovea_job_estimated_bytes{route}`: histogram of the jobs' estimated peak memory;
//!   `fovea_job_estimated_bytes_last{route}`: the last one.
//! - `fovea_memory_budget_bytes`, `fovea_memory_used_bytes`, `fovea_memory_waiting_jobs`: the
//!   budget over running jobs now; `fovea_memory_refused_total`: jobs that waited in vain (503).
//!
//! Routes are the matched route pattern (`/v1/filter/gaussian`), never the raw path, so an
//! attacker cannot grow the label set; unmatched paths count as `unmatched`.

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

use crate::jobs::{MemoryBudget, PoolStats};

/// Labels of the request counter.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RequestLabels {
    /// Matched route pattern.
    pub route: String,
    /// HTTP method.
    pub method: String,
    /// Status code.
    pub status: u16,
}

/// Labels of the latency histogram.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RouteLabels {
    /// Matched route pattern.
    pub route: String,
}

fn latency_histogram() -> Histogram {
    // 0.5 ms .. ~33 s.
    Histogram::new(exponential_buckets(0.0005, 2.0, 17))
}

/// The request metrics; pool metrics are read from [`PoolStats`] at scrape time.
pub struct Metrics {
    requests: Family<RequestLabels, Counter>,
    latency: Family<RouteLabels, Histogram, fn() -> Histogram>,
    queue_depth: Gauge<i64, AtomicI64>,
    busy: Gauge<i64, AtomicI64>,
    workers: Gauge<i64, AtomicI64>,
    estimate: Family<RouteLabels, Histogram, fn() -> Histogram>,
    estimate_last: Family<RouteLabels, Gauge<i64, AtomicI64>>,
    registry: Registry,
    pool: Arc<PoolStats>,
    memory: Option<Arc<MemoryBudget>>,
}

fn bytes_histogram() -> Histogram {
    // 64 KiB .. 64 GiB.
    Histogram::new(exponential_buckets(65536.0, 4.0, 11))
}

impl Metrics {
    /// Registers every metric.
    pub fn new(pool: Arc<PoolStats>, workers: usize) -> Self {
        let mut registry = Registry::with_prefix("fovea");
        let requests = Family::<RequestLabels, Counter>::default();
        let latency = Family::<RouteLabels, Histogram, fn() -> Histogram>::new_with_constructor(
            latency_histogram,
        );
        let queue_depth = Gauge::<i64, AtomicI64>::default();
        let busy = Gauge::<i64, AtomicI64>::default();
        let workers_g = Gauge::<i64, AtomicI64>::default();
        workers_g.set(workers as i64);
        registry.register(
            "http_requests",
            "HTTP answers by route, method and status",
            requests.clone(),
        );
        registry.register(
            "http_request_duration_seconds",
            "HTTP latency by route",
            latency.clone(),
        );
        registry.register(
            "jobs_queue_depth",
            "Jobs waiting for a worker",
            queue_depth.clone(),
        );
        registry.register("jobs_busy_workers", "Workers running a job", busy.clone());
        registry.register("jobs_workers", "Worker threads", workers_g.clone());
        let estimate = Family::<RouteLabels, Histogram, fn() -> Histogram>::new_with_constructor(
            bytes_histogram,
        );
        let estimate_last = Family::<RouteLabels, Gauge<i64, AtomicI64>>::default();
        registry.register(
            "job_estimated_bytes",
            "Estimated peak memory of each job, by route",
            estimate.clone(),
        );
        registry.register(
            "job_estimated_bytes_last",
            "Estimated peak memory of the last job, by route",
            estimate_last.clone(),
        );
        Self {
            estimate,
            estimate_last,
            memory: None,
            requests,
            latency,
            queue_depth,
            busy,
            workers: workers_g,
            registry,
            pool,
        }
    }

    /// Also exposes the pool's memory budget.
    pub fn with_memory(mut self, memory: Arc<MemoryBudget>) -> Self {
        self.memory = Some(memory);
        self
    }

    /// Records one job's estimated peak memory.
    pub fn observe_estimate(&self, route: &str, bytes: u64) {
        let labels = RouteLabels {
            route: route.to_string(),
        };
        self.estimate.get_or_create(&labels).observe(bytes as f64);
        self.estimate_last
            .get_or_create(&labels)
            .set(bytes.min(i64::MAX as u64) as i64);
    }

    /// Records one answer.
    pub fn observe(&self, route: &str, method: &str, status: u16, seconds: f64) {
        self.requests
            .get_or_create(&RequestLabels {
                route: route.to_string(),
                method: method.to_string(),
                status,
            })
            .inc();
        self.latency
            .get_or_create(&RouteLabels {
                route: route.to_string(),
            })
            .observe(seconds);
    }

    /// The Prometheus text exposition.
    pub fn render(&self) -> String {
        let p = &self.pool;
        self.queue_depth
            .set(p.queued.load(Ordering::Relaxed) as i64);
        self.busy.set(p.busy.load(Ordering::Relaxed) as i64);
        let _ = &self.workers;
        let mut out = String::new();
        let _ = prometheus_client::encoding::text::encode_registry(&mut out, &self.registry);
        // Pool counters live in the pool as plain atomics; expose them as constant counters.
        let mut extra = Registry::with_prefix("fovea");
        let counters: [(&str, &str, &AtomicU64); 4] = [
            (
                "jobs_completed",
                "Jobs that ran to completion",
                &p.completed,
            ),
            (
                "jobs_rejected",
                "Jobs refused because the queue was full",
                &p.rejected,
            ),
            (
                "jobs_timed_out",
                "Jobs cancelled at their deadline",
                &p.timed_out,
            ),
            ("jobs_panicked", "Jobs that panicked", &p.panicked),
        ];
        for (name, help, v) in counters {
            extra.register(name, help, ConstCounter::new(v.load(Ordering::Relaxed)));
        }
        if let Some(m) = &self.memory {
            let gauge = |v: u64| {
                let g = Gauge::<i64, AtomicI64>::default();
                g.set(v.min(i64::MAX as u64) as i64);
                g
            };
            extra.register(
                "memory_budget_bytes",
                "Budget of estimated memory over running jobs (--max-memory)",
                gauge(m.limit()),
            );
            extra.register(
                "memory_used_bytes",
                "Estimated memory held by running jobs",
                gauge(m.used()),
            );
            extra.register(
                "memory_waiting_jobs",
                "Jobs waiting for the memory budget",
                gauge(m.waiting.load(Ordering::Relaxed) as u64),
            );
            extra.register(
                "memory_refused",
                "Jobs that did not fit the memory budget before their deadline (503)",
                ConstCounter::new(m.refused.load(Ordering::Relaxed)),
            );
        }
        let _ = prometheus_client::encoding::text::encode_registry(&mut out, &extra);
        let _ = prometheus_client::encoding::text::encode_eof(&mut out);
        out
    }
}
