//! SIGTERM during a job: the job finishes and is answered, new connections are refused, and the
//! process exits 0.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;

#[tokio::test]
async fn sigterm_lets_the_running_job_finish_and_exits_zero() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fovea"))
        .args(["serve", "--addr", "127.0.0.1:0", "--workers", "1"])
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
    let base = format!("http://{addr}");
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
