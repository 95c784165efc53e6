//! Cost admission: a job over --max-job-bytes is a 422 naming the limit and the estimate; jobs
//! that do not fit the --max-memory budget together wait for each other, or get 503 with
//! Retry-After when the wait would pass their deadline; the estimate is in /metrics; parameter
//! caps against the image size.

use std::time::{Duration, Instant};

use fovea::http::error::ApiError;
use fovea::http::op::{Inputs, OpCtx, Operation, entry};
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::common::*;

/// A job that states its own estimate and holds a worker for `ms` milliseconds.
struct Hog;

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct HogRequest {
    bytes: u64,
    ms: u64,
}

#[derive(Serialize, ToSchema)]
struct HogResponse {
    waited_ms: f64,
}

impl Operation for Hog {
    type Request = HogRequest;
    type Response = HogResponse;
    const PATH: &'static str = "/v1/test/hog";
    const SUMMARY: &'static str = "holds memory";
    const MAIN_IMAGE: bool = false;
    fn example() -> serde_json::Value {
        json!({"bytes": 1, "ms": 1})
    }
    fn peak_bytes(req: &HogRequest, _: &Inputs) -> u64 {
        req.bytes
    }
    fn run(req: HogRequest, ctx: &mut OpCtx<'_>) -> Result<HogResponse, ApiError> {
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(req.ms) {
            ctx.stop().check().map_err(ApiError::from)?;
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(HogResponse { waited_ms: 0.0 })
    }
}

fn gaussian(side: usize) -> serde_json::Value {
    json!({"image": raw(side, side, 1, &vec![0.5; side * side]), "sigma": 1})
}

#[tokio::test]
async fn over_max_job_bytes_is_422_naming_limit_and_estimate() {
    let mut cfg = config();
    cfg.max_job_bytes = 1 << 20;
    let s = start(cfg).await;
    // 64 x 64 gray is 16 KiB of f32: far below 1 MiB; 512 x 512 is 1 MiB alone.
    assert_eq!(
        s.post("/v1/filter/gaussian", &gaussian(64)).await.status(),
        200
    );
    let p = problem(s.post("/v1/filter/gaussian", &gaussian(512)).await, 422).await;
    let detail = p["detail"].as_str().unwrap();
    assert!(
        detail.contains("--max-job-bytes") && detail.contains("1048576 bytes"),
        "{detail}"
    );
    assert!(detail.contains("estimated peak memory"), "{detail}");
    let metrics = s.get("/metrics").await.text().await.unwrap();
    let line = metrics
        .lines()
        .find(|l| l.starts_with("fovea_job_estimated_bytes_last{route=\"/v1/filter/gaussian\"}"))
        .unwrap_or_else(|| panic!("no estimate metric:\n{metrics}"));
    let last: f64 = line.rsplit(' ').next().unwrap().parse().unwrap();
    assert!(last > (1 << 20) as f64, "{line}");
    assert!(
        metrics.contains("fovea_job_estimated_bytes_count{route=\"/v1/filter/gaussian\"} 2"),
        "{metrics}"
    );
    assert!(metrics.contains("fovea_memory_budget_bytes"), "{metrics}");
}

#[tokio::test]
async fn jobs_over_the_budget_together_wait_then_run() {
    let mut cfg = config();
    cfg.pool = fovea::jobs::PoolConfig {
        workers: 4,
        queue: 4,
    };
    cfg.max_memory = 1000;
    let s = start_with(cfg, vec![entry::<Hog>()]).await;
    // Three jobs of 600 bytes: only one fits at a time, so they run one after another.
    let t = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..3 {
        let (c, b) = (s.client.clone(), s.base.clone());
        tasks.push(tokio::spawn(async move {
            c.post(format!("{b}/v1/test/hog"))
                .json(&json!({"bytes": 600, "ms": 150}))
                .send()
                .await
                .unwrap()
                .status()
        }));
    }
    for task in tasks {
        assert_eq!(task.await.unwrap(), 200);
    }
    // Serialised by the budget, not run side by side on the 4 workers.
    assert!(
        t.elapsed() >= Duration::from_millis(440),
        "{:?}",
        t.elapsed()
    );
    // A job larger than the whole budget is a 422 naming --max-memory.
    let p = problem(
        s.post("/v1/test/hog", &json!({"bytes": 1001, "ms": 1}))
            .await,
        422,
    )
    .await;
    assert!(
        p["detail"].as_str().unwrap().contains("--max-memory"),
        "{p}"
    );
    assert_eq!(s.state.pool().memory().used(), 0);
}

#[tokio::test]
async fn a_job_that_cannot_fit_before_its_deadline_gets_503_with_retry_after() {
    let mut cfg = config();
    cfg.pool = fovea::jobs::PoolConfig {
        workers: 2,
        queue: 2,
    };
    cfg.max_memory = 1000;
    cfg.deadline = Duration::from_millis(1500);
    let s = start_with(cfg, vec![entry::<Hog>()]).await;
    let (c, b) = (s.client.clone(), s.base.clone());
    let holder = tokio::spawn(async move {
        c.post(format!("{b}/v1/test/hog"))
            .json(&json!({"bytes": 900, "ms": 1400}))
            .send()
            .await
            .unwrap()
            .status()
    });
    while s.state.pool().memory().used() == 0 {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let t = Instant::now();
    let resp = s
        .post("/v1/test/hog", &json!({"bytes": 200, "ms": 1}))
        .await;
    assert_eq!(resp.headers()["retry-after"], "1");
    let p = problem(resp, 503).await;
    assert!(
        p["detail"].as_str().unwrap().contains("memory budget"),
        "{p}"
    );
    // It waited (up to shortly before its deadline), then answered before the deadline.
    assert!(
        t.elapsed() < Duration::from_millis(1500),
        "{:?}",
        t.elapsed()
    );
    assert_eq!(holder.await.unwrap(), 200);
    let metrics = s.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics.contains("fovea_memory_refused_total 1"),
        "{metrics}"
    );
}

#[tokio::test]
async fn parameter_caps_follow_the_image_size() {
    let s = start(config()).await;
    // 40 disparities on a 32-pixel-wide pair.
    let img = raw(32, 8, 1, &vec![0.5; 256]);
    let p = problem(
        s.post(
            "/v1/stereo/disparity",
            &json!({"left": img, "right": img, "max_disparity": 40}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["max_disparity"]);
    // A 16 x 16 image is 1 x 1 after 4 halvings: 5 levels at most.
    let img = raw(16, 16, 1, &vec![0.5; 256]);
    let ok = s
        .post(
            "/v1/filter/pyramid",
            &json!({"image": img, "kind": "gaussian", "levels": 5}),
        )
        .await;
    assert_eq!(ok.status(), 200);
    let p = problem(
        s.post(
            "/v1/filter/pyramid",
            &json!({"image": img, "kind": "laplacian", "levels": 6}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["levels"]);
    // More superpixels than pixels.
    let p = problem(
        s.post(
            "/v1/segment/slic",
            &json!({"image": raw(4, 4, 1, &[0.5; 16]), "segments": 17}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["segments"]);
}
