//! The connection layer against slow and many clients: header and body read timeouts, the
//! connection cap, idle keep-alive connections, and answers given before a body is read
//! arriving whole instead of as a reset.

use std::time::{Duration, Instant};

use fovea::http::serve::ConnectionLimits;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::common::*;

fn addr(s: &Server) -> String {
    s.base.trim_start_matches("http://").to_string()
}

/// Reads until the peer closes or `within` passes; true when it closed.
async fn closed_within(conn: &mut TcpStream, within: Duration) -> bool {
    let mut buf = [0u8; 4096];
    let until = Instant::now() + within;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, conn.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return true,
            Ok(Ok(_)) => continue,
            Err(_) => return false,
        }
    }
}

#[tokio::test]
async fn dribbling_headers_neither_block_health_nor_stay_open() {
    let mut cfg = config();
    cfg.connections = ConnectionLimits {
        header_read_timeout: Duration::from_millis(800),
        ..ConnectionLimits::default()
    };
    let s = start(cfg).await;
    let a = addr(&s);
    // 64 half-open connections that send a header byte every 100 ms.
    let mut dribblers = Vec::new();
    for _ in 0..64 {
        let mut c = TcpStream::connect(&a).await.unwrap();
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
            .await
            .unwrap();
        dribblers.push(c);
    }
    let keep = tokio::spawn(async move {
        for _ in 0..5 {
            for c in dribblers.iter_mut() {
                let _ = c.write_all(b"a").await;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        dribblers
    });
    // Meanwhile /healthz answers at once (bounded, not timed: a hang fails the test).
    for _ in 0..5 {
        let r = tokio::time::timeout(Duration::from_secs(1), s.get("/healthz"))
            .await
            .expect("/healthz took over 1 s beside 64 dribbling connections");
        assert_eq!(r.status(), 200);
    }
    let mut dribblers = keep.await.unwrap();
    // Each is closed once its header time is up (a 408 may precede the close).
    for c in dribblers.iter_mut() {
        assert!(
            closed_within(c, Duration::from_secs(5)).await,
            "a connection dribbling headers was never closed"
        );
    }
    s.stop().await;
}

#[tokio::test]
async fn an_idle_keep_alive_connection_is_closed_after_the_header_timeout() {
    let mut cfg = config();
    cfg.connections.header_read_timeout = Duration::from_millis(500);
    let s = start(cfg).await;
    let mut c = TcpStream::connect(addr(&s)).await.unwrap();
    c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut buf = [0u8; 1024];
    let n = c.read(&mut buf).await.unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"));
    assert!(
        closed_within(&mut c, Duration::from_secs(5)).await,
        "idle keep-alive connection left open"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_body_that_stops_arriving_is_a_408() {
    let mut cfg = config();
    cfg.connections.body_read_timeout = Duration::from_millis(400);
    let s = start(cfg).await;
    let mut c = TcpStream::connect(addr(&s)).await.unwrap();
    c.write_all(
        b"POST /v1/filter/gaussian HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"sigma\": 1,",
    )
    .await
    .unwrap();
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), c.read_to_end(&mut out)).await;
    let text = String::from_utf8_lossy(&out);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(text.contains("\"field\":\"body\""), "{text}");
    s.stop().await;
}

#[tokio::test]
async fn answers_before_the_body_is_read_arrive_whole() {
    let mut cfg = config();
    cfg.max_body_bytes = 1 << 20;
    let s = start(cfg).await;
    // 16 MiB bodies to a route that does not exist and over the body limit: the client's whole
    // upload goes through (a socket closed with unread data would reset it: "broken pipe"),
    // then it reads the answer.
    let n = 16usize << 20;
    for (path, status) in [("/v1/no/such/route", "404"), ("/v1/filter/gaussian", "413")] {
        let mut c = TcpStream::connect(addr(&s)).await.unwrap();
        let head = format!(
            "POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {n}\r\n\r\n"
        );
        c.write_all(head.as_bytes()).await.unwrap();
        let chunk = vec![b' '; 1 << 16];
        for _ in 0..n / chunk.len() {
            c.write_all(&chunk)
                .await
                .unwrap_or_else(|e| panic!("{path}: the upload was cut: {e}"));
        }
        let mut out = Vec::new();
        let _ = tokio::time::timeout(Duration::from_secs(20), c.read_to_end(&mut out)).await;
        let text = String::from_utf8_lossy(&out);
        assert!(
            text.starts_with(&format!("HTTP/1.1 {status}")),
            "{path}: {text}"
        );
        assert!(text.contains("application/problem+json"), "{path}: {text}");
    }
    s.stop().await;
}

#[tokio::test]
async fn beyond_the_connection_cap_new_connections_wait() {
    let mut cfg = config();
    cfg.connections = ConnectionLimits {
        max_connections: 1,
        header_read_timeout: Duration::from_secs(30),
        ..ConnectionLimits::default()
    };
    let s = start(cfg).await;
    // One connection holds the only slot (a request started, headers not finished).
    let mut holder = TcpStream::connect(addr(&s)).await.unwrap();
    holder
        .write_all(b"GET /healthz HTTP/1.1\r\n")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let client = reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_millis(500))
        .build()
        .unwrap();
    let url = format!("{}/healthz", s.base);
    assert!(
        client.get(&url).send().await.is_err(),
        "a second connection was served beside the cap of 1"
    );
    drop(holder);
    let mut ok = false;
    for _ in 0..20 {
        if client
            .get(&url)
            .send()
            .await
            .is_ok_and(|r| r.status() == 200)
        {
            ok = true;
            break;
        }
    }
    assert!(ok, "the slot never came back after the holder left");
    s.stop().await;
}
