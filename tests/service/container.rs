//! The binary started the way `docker/Dockerfile` starts it, read from the Dockerfile itself:
//! its `ENV` (`FOVEA_ADDR=0.0.0.0:8080`, `FOVEA_LOG_FORMAT=json`), `USER` (uid 10001, when the
//! test runs as root and can switch), `/` as the working directory, `ENTRYPOINT` + `CMD`, and
//! the `HEALTHCHECK` command, which must pass while it serves and fail once it has stopped;
//! `STOPSIGNAL` ends it with exit 0. The port is a free one instead of 8080 (tests run side by
//! side); everything else is as written. `docker/check.sh` lints the files themselves.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The Dockerfile's instructions of the final stage, continuation lines joined.
fn final_stage() -> Vec<(String, String)> {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docker/Dockerfile")).unwrap();
    let mut joined = Vec::new();
    let mut cur = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('#') && cur.is_empty() || t.is_empty() {
            continue;
        }
        if let Some(head) = t.strip_suffix('\\') {
            cur.push_str(head);
            cur.push(' ');
        } else {
            cur.push_str(t);
            joined.push(std::mem::take(&mut cur));
        }
    }
    let mut stage = Vec::new();
    for l in joined {
        let (ins, rest) = l.split_once(' ').unwrap_or((&l, ""));
        let ins = ins.to_ascii_uppercase();
        if ins == "FROM" {
            stage.clear();
        }
        stage.push((ins, rest.trim().to_string()));
    }
    stage
}

fn json_args(s: &str) -> Vec<String> {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("not exec form {s:?}: {e}"))
}

struct Image {
    env: BTreeMap<String, String>,
    user: Option<(u32, u32)>,
    start: Vec<String>,
    health: Vec<String>,
    stop_signal: String,
}

fn image() -> Image {
    let mut img = Image {
        env: BTreeMap::new(),
        user: None,
        start: Vec::new(),
        health: Vec::new(),
        stop_signal: "SIGTERM".into(),
    };
    let (mut entry, mut cmd) = (Vec::new(), Vec::new());
    for (ins, rest) in final_stage() {
        match ins.as_str() {
            "ENV" => {
                for kv in rest.split_whitespace() {
                    let (k, v) = kv.split_once('=').expect("ENV key=value");
                    img.env.insert(k.into(), v.trim_matches('"').into());
                }
            }
            "USER" => {
                let (u, g) = rest.split_once(':').unwrap_or((&rest, &rest));
                img.user = Some((u.parse().unwrap(), g.parse().unwrap()));
            }
            "ENTRYPOINT" => entry = json_args(&rest),
            "CMD" => cmd = json_args(&rest),
            "HEALTHCHECK" => {
                let at = rest.find("CMD ").expect("HEALTHCHECK CMD");
                img.health = json_args(&rest[at + 4..]);
            }
            "STOPSIGNAL" => img.stop_signal = rest,
            _ => {}
        }
    }
    img.start = entry.into_iter().chain(cmd).collect();
    img
}

/// The binary where the image has it (`/usr/local/bin/fovea`): a world-readable copy, so the
/// image's user can run it whatever the permissions of the build folder.
fn installed_binary(dir: &std::path::Path) -> std::path::PathBuf {
    use std::os::unix::fs::PermissionsExt;
    std::fs::create_dir_all(dir).unwrap();
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let bin = dir.join("fovea");
    std::fs::copy(env!("CARGO_BIN_EXE_fovea"), &bin).unwrap();
    std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
    bin
}

fn command(
    img: &Image,
    bin: &std::path::Path,
    args: &[String],
    addr: &str,
    as_user: bool,
) -> Command {
    use std::os::unix::process::CommandExt;
    assert!(args[0].ends_with("/fovea"), "{args:?}");
    let mut c = Command::new(bin);
    c.args(&args[1..]).current_dir("/").env_clear();
    c.env(
        "PATH",
        "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
    );
    for (k, v) in &img.env {
        c.env(k, v);
    }
    c.env("FOVEA_ADDR", addr);
    if let (true, Some((uid, gid))) = (as_user, img.user) {
        c.uid(uid).gid(gid);
    }
    c
}

#[tokio::test]
async fn the_binary_runs_as_the_image_runs_it() {
    let img = image();
    assert_eq!(
        img.env.get("FOVEA_ADDR").map(String::as_str),
        Some("0.0.0.0:8080")
    );
    assert_eq!(
        img.env.get("FOVEA_LOG_FORMAT").map(String::as_str),
        Some("json")
    );
    assert_eq!(img.user, Some((10001, 10001)));
    assert_eq!(img.stop_signal, "SIGTERM");
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    if !root {
        eprintln!("not root: running as the current user instead of uid 10001");
    }
    let dir = std::env::temp_dir().join(format!("fovea-container-{}", std::process::id()));
    let bin = installed_binary(&dir);
    let port = std::net::TcpListener::bind("0.0.0.0:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = img.env["FOVEA_ADDR"].replace(":8080", &format!(":{port}"));
    assert_eq!(addr, format!("0.0.0.0:{port}"));
    let health = |expect_ok: bool| {
        let out = command(&img, &bin, &img.health, &addr, root)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(
            out.status.success(),
            expect_ok,
            "HEALTHCHECK {:?}: {:?} {}",
            img.health,
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    };
    health(false);

    let mut child = command(&img, &bin, &img.start, &addr, root)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // Every log line is one JSON object; one of the start-up lines (after e.g. the models
    // loaded) says where it listens.
    let listening = format!("0.0.0.0:{port}");
    let mut startup = Vec::new();
    loop {
        let line = lines
            .next()
            .expect("no line says where it listens")
            .unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("not JSON: {line:?}: {e}"));
        let says = v["fields"]["message"]
            .as_str()
            .is_some_and(|m| m.contains(&listening));
        startup.push(v);
        if says {
            break;
        }
        assert!(
            startup.len() < 8,
            "no start-up line names {listening}: {startup:?}"
        );
    }
    if root {
        let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).unwrap();
        let uid = status.lines().find(|l| l.starts_with("Uid:")).unwrap();
        assert_eq!(
            uid.split_whitespace().nth(2),
            Some("10001"),
            "the effective uid: {uid}"
        );
    }
    let rest = std::thread::spawn(move || lines.map(|l| l.unwrap()).collect::<Vec<_>>());

    // The HEALTHCHECK passes while it serves, and it serves on loopback and the public address.
    let t = Instant::now();
    health(true);
    assert!(
        t.elapsed() < Duration::from_secs(3),
        "HEALTHCHECK took {:?}",
        t.elapsed()
    );
    let client = reqwest::Client::builder().no_proxy().build().unwrap();
    let example = fovea::http::operations()
        .into_iter()
        .find(|o| o.path == "/v1/filter/gaussian")
        .unwrap()
        .example;
    let resp = client
        .post(format!("http://127.0.0.1:{port}/v1/filter/gaussian"))
        .json(&example)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);

    assert_eq!(
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) },
        0,
        "STOPSIGNAL"
    );
    let status = tokio::task::spawn_blocking(move || child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success(), "exit status {status:?}");
    for line in rest.join().unwrap() {
        serde_json::from_str::<serde_json::Value>(&line)
            .unwrap_or_else(|e| panic!("log line not JSON: {line:?}: {e}"));
    }
    health(false);
    std::fs::remove_dir_all(&dir).ok();
}
