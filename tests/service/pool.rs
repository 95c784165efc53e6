//! The pool under pressure: 503 with Retry-After when full, 504 at the deadline, 500 on a panic;
//! the service answers the next request each time.

use std::time::Duration;

use fovea::http::error::ApiError;
use fovea::http::op::{OpCtx, Operation, entry};
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::common::*;

/// An operation that panics, to prove the worker survives.
struct Panics;

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct PanicRequest {}

#[derive(Serialize, ToSchema)]
struct PanicResponse {}

impl Operation for Panics {
    type Request = PanicRequest;
    type Response = PanicResponse;
    const PATH: &'static str = "/v1/test/panic";
    const SUMMARY: &'static str = "panics";
    const MAIN_IMAGE: bool = false;
    fn example() -> serde_json::Value {
        json!({})
    }
    fn run(_: PanicRequest, _: &mut OpCtx<'_>) -> Result<PanicResponse, ApiError> {
        panic!("deliberate test panic")
    }
}

fn small() -> serde_json::Value {
    json!({"image": raw(2, 2, 1, &[0.0, 1.0, 0.5, 0.25]), "sigma": 1})
}

#[tokio::test]
async fn full_queue_answers_503_with_retry_after() {
    let mut cfg = config();
    cfg.pool = fovea::jobs::PoolConfig {
        workers: 1,
        queue: 0,
    };
    let s = start(cfg).await;
    let slow = slow_convolve_body(512, 41);
    let base = s.base.clone();
    let client = s.client.clone();
    let first = tokio::spawn({
        let (client, base, slow) = (client.clone(), base.clone(), slow.clone());
        async move {
            client
                .post(format!("{base}/v1/filter/convolve"))
                .json(&slow)
                .send()
                .await
                .unwrap()
                .status()
        }
    });
    // Wait until the slow job occupies the only worker.
    wait_busy(
        &s,
        |n| n > 0,
        Duration::from_secs(30),
        "the slow job never started",
    )
    .await;
    let resp = s.post("/v1/filter/gaussian", &small()).await;
    assert!(resp.headers().contains_key("retry-after"));
    assert!(resp.headers().contains_key("server-timing"));
    problem(resp, 503).await;
    assert_eq!(first.await.unwrap(), 200);
    assert_eq!(s.post("/v1/filter/gaussian", &small()).await.status(), 200);
    let text = s.get("/metrics").await.text().await.unwrap();
    assert!(text.contains("fovea_jobs_rejected_total 1"), "{text}");
    s.stop().await;
}

#[tokio::test]
async fn deadline_answers_504_and_frees_the_worker() {
    let mut cfg = config();
    cfg.pool = fovea::jobs::PoolConfig {
        workers: 1,
        queue: 2,
    };
    cfg.deadline = Duration::from_millis(150);
    let s = start(cfg).await;
    let t = std::time::Instant::now();
    let resp = s
        .post("/v1/filter/convolve", &slow_convolve_body(1024, 61))
        .await;
    problem(resp, 504).await;
    assert!(
        t.elapsed() < Duration::from_secs(3),
        "504 came after {:?}",
        t.elapsed()
    );
    // The cancelled kernel stops at its next check (the whole job would take many seconds), and
    // the worker serves the next request.
    wait_busy(
        &s,
        |n| n == 0,
        Duration::from_secs(3),
        "the cancelled job still holds the worker",
    )
    .await;
    // The next small job is answered. Other tests of this binary share the process's rayon
    // pool, so under CI load one small job can itself miss the 150 ms deadline: a few tries, each
    // 200 or 504, and one must be 200.
    let mut timed_out = 1;
    let mut answered = false;
    for _ in 0..10 {
        let status = s.post("/v1/filter/gaussian", &small()).await.status();
        assert!(status == 200 || status == 504, "{status}");
        if status == 200 {
            answered = true;
            break;
        }
        timed_out += 1;
    }
    assert!(
        answered,
        "no small job was answered within the deadline in 10 tries"
    );
    let text = s.get("/metrics").await.text().await.unwrap();
    let counted: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("fovea_jobs_timed_out_total "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no fovea_jobs_timed_out_total in {text}"));
    assert!(
        (1..=timed_out).contains(&counted),
        "{counted} timed out, {timed_out} 504s: {text}"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_panicking_kernel_answers_500_and_the_worker_lives_on() {
    let mut cfg = config();
    cfg.pool = fovea::jobs::PoolConfig {
        workers: 1,
        queue: 2,
    };
    let mut ops = fovea::http::operations();
    ops.push(entry::<Panics>());
    let s = start_with(cfg, ops).await;
    let resp = s
        .client
        .post(format!("{}/v1/test/panic", s.base))
        .header("x-request-id", "boom-1")
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    let p = problem(resp, 500).await;
    assert!(p["detail"].as_str().unwrap().contains("boom-1"));
    assert!(
        !p["detail"].as_str().unwrap().contains("deliberate"),
        "internal details leak"
    );
    for _ in 0..3 {
        assert_eq!(s.post("/v1/filter/gaussian", &small()).await.status(), 200);
    }
    s.stop().await;
}
