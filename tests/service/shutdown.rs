//! SIGTERM: the service keeps serving with `/readyz` at 503 for its drain delay, then stops
//! accepting, lets the running job finish and be answered, and exits 0.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;

/// Starts the release binary with `args` after `serve --addr 127.0.0.1:0`; returns the child
/// and its base URL (read from its first log line).
fn spawn_server(args: &[&str]) -> (std::process::Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .args(["serve", "--addr", "127.0.0.1:0"])
        .args(args)
        .env("FOVEA_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The first log line names the bound address.
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let addr = loop {
        let line = lines.next().expect("server printed nothing").unwrap();
        if let Some(rest) = line.split("listening on ").nth(1) {
            break rest.split_whitespace().next().unwrap().to_string();
        }
    };
    // Keep draining the log so the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (child, format!("http://{addr}"))
}

#[tokio::test]
async fn sigterm_lets_the_running_job_finish_and_exits_zero() {
    let (mut child, base) = spawn_server(&["--workers", "1", "--drain-delay", "0"]);
    let client = reqwest::Client::builder().no_proxy().build().unwrap();
    let body = slow_convolve_body(512, 41);
    let t = Instant::now();
    let job = tokio::spawn({
        let (client, base) = (client.clone(), base.clone());
        async move {
            client
                .post(format!("{base}/v1/filter/convolve"))
                .json(&body)
                .send()
                .await
                .unwrap()
        }
    });
    // Wait until the server has the request, then SIGTERM it.
    loop {
        let m = client
            .get(format!("{base}/metrics"))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        if m.contains("fovea_jobs_busy_workers 1") {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the job never started"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let resp = job.await.unwrap();
    assert_eq!(resp.status(), 200, "in-flight job must be answered");
    let body: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(body["image"]["width"], 512);
    let status = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success(), "exit status {status:?}");
    assert!(
        client.get(format!("{base}/healthz")).send().await.is_err(),
        "still accepting after shutdown"
    );
}

#[tokio::test]
async fn sigterm_keeps_serving_through_the_drain_delay_with_readyz_503() {
    let delay = Duration::from_millis(1500);
    let (mut child, base) = spawn_server(&["--workers", "1", "--drain-delay", "1.5"]);
    // A client without connection reuse: every request is a new connection, as a load
    // balancer's health checks are.
    let client = reqwest::Client::builder()
        .no_proxy()
        .pool_max_idle_per_host(0)
        .build()
        .unwrap();
    assert_eq!(
        client
            .get(format!("{base}/readyz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let t = Instant::now();
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    // Within the delay: not ready, but alive and serving, each answer closing its connection.
    let mut seen_503 = false;
    while t.elapsed() < delay / 2 {
        let r = client.get(format!("{base}/readyz")).send().await.unwrap();
        if r.status() == 503 {
            seen_503 = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(seen_503, "/readyz never turned 503 after SIGTERM");
    assert_eq!(
        client
            .get(format!("{base}/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let body = serde_json::json!({"image": data(&home_jpg()), "sigma": 1.0});
    let r = client
        .post(format!("{base}/v1/filter/gaussian"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.status(),
        200,
        "a request during the drain delay is served"
    );
    assert_eq!(r.headers()["connection"], "close");
    assert!(t.elapsed() < delay, "the checks took longer than the delay");
    let status = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success(), "exit status {status:?}");
    assert!(
        t.elapsed() >= delay,
        "exited after {:?}, before the drain delay",
        t.elapsed()
    );
    assert!(client.get(format!("{base}/healthz")).send().await.is_err());
}

#[tokio::test]
async fn a_bad_drain_delay_is_refused_at_start() {
    let out = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .args(["serve", "--addr", "127.0.0.1:0", "--drain-delay=-1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--drain-delay"), "{err}");
}

#[tokio::test]
async fn without_a_readiness_probe_sigterm_skips_the_drain_delay() {
    // Nothing asked /readyz: no load balancer is watching, so there is nothing to wait for.
    let (mut child, base) = spawn_server(&["--workers", "1", "--drain-delay", "30"]);
    let client = reqwest::Client::builder().no_proxy().build().unwrap();
    assert_eq!(
        client
            .get(format!("{base}/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = tokio::time::timeout(
        Duration::from_secs(10),
        tokio::task::spawn_blocking(move || child.wait()),
    )
    .await
    .expect("waited for a drain delay nobody needed")
    .unwrap()
    .unwrap();
    assert!(status.success(), "exit status {status:?}");
}
