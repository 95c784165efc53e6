//! The playground and reference pages (`/`, `/playground`, `/docs`) and their assets: served
//! with the right media types, everything they reference is served by the binary itself (no
//! other host named anywhere), open without an API key, and the bundled samples run.
//! The pages' behaviour in a real browser: tests/browser (run by .ci/run).

use std::collections::{BTreeSet, HashMap};

use fovea::http::access::AccessConfig;
use fovea::http::web::{ASSETS, CONTENT_SECURITY_POLICY};
use serde_json::json;

use crate::common::*;

/// Every quoted string in `text` that starts with `prefix` (up to the closing quote).
fn quoted_starting_with(text: &str, prefix: &str) -> Vec<String> {
    let mut out = Vec::new();
    for quote in ['"', '\''] {
        let pat = format!("{quote}{prefix}");
        let mut rest = text;
        while let Some(i) = rest.find(&pat) {
            let tail = &rest[i + 1..];
            let end = tail.find(quote).unwrap_or(tail.len());
            out.push(tail[..end].to_string());
            rest = &tail[end..];
        }
    }
    out
}

#[tokio::test]
async fn pages_and_assets_are_served_with_their_media_types() {
    let s = start(config()).await;
    for (path, ty) in [
        ("/", "text/html; charset=utf-8"),
        ("/playground", "text/html; charset=utf-8"),
        ("/docs", "text/html; charset=utf-8"),
        ("/web/style.css", "text/css; charset=utf-8"),
        ("/web/js/playground.js", "text/javascript; charset=utf-8"),
        ("/web/samples/home.jpg", "image/jpeg"),
        ("/web/samples/pair_a.png", "image/png"),
    ] {
        let r = s.get(path).await;
        assert_eq!(r.status(), 200, "{path}");
        assert_eq!(r.headers()["content-type"], ty, "{path}");
        assert_eq!(r.headers()["x-content-type-options"], "nosniff", "{path}");
        if ty.starts_with("text/html") {
            assert_eq!(
                r.headers()["content-security-policy"],
                CONTENT_SECURITY_POLICY
            );
        }
        assert!(!r.bytes().await.unwrap().is_empty(), "{path}");
    }
    // The pages are not API routes: anything else under /web/ is the usual 404.
    problem(s.get("/web/nope.js").await, 404).await;
    s.stop().await;
}

#[tokio::test]
async fn everything_the_pages_reference_is_served_here_and_no_other_host_is_named() {
    let s = start(config()).await;
    let served: BTreeSet<&str> = ASSETS.iter().map(|a| a.path).collect();
    let mut referenced = BTreeSet::new();
    for asset in ASSETS {
        let body = s.get(asset.path).await.bytes().await.unwrap();
        assert_eq!(&body[..], asset.bytes, "{}", asset.path);
        if !asset.media_type.starts_with("text/") {
            continue;
        }
        let text = std::str::from_utf8(asset.bytes).unwrap();
        // No URL of another host, nor a protocol-relative one: the pages work offline.
        for bad in ["http://", "https://", "\"//", "'//"] {
            assert!(!text.contains(bad), "{} contains {bad}", asset.path);
        }
        if asset.media_type.starts_with("text/css") {
            assert!(
                !text.contains("url(") && !text.contains("@import"),
                "{}",
                asset.path
            );
        }
        for r in quoted_starting_with(text, "/web/") {
            referenced.insert(r);
        }
        if asset.path.ends_with(".js") {
            for r in quoted_starting_with(text, "./") {
                referenced.insert(format!("/web/js/{}", &r[2..]));
            }
        }
    }
    assert!(referenced.len() > 10, "{referenced:?}");
    for r in &referenced {
        assert!(served.contains(r.as_str()), "{r} is referenced, not served");
        assert_eq!(s.get(r).await.status(), 200, "{r}");
    }
    // Every JS module and sample is reachable from a page.
    for a in ASSETS
        .iter()
        .filter(|a| a.path.starts_with("/web/js/") || a.path.starts_with("/web/samples/"))
    {
        assert!(referenced.contains(a.path), "{} is not referenced", a.path);
    }
    s.stop().await;
}

#[tokio::test]
async fn pages_and_assets_need_no_key_when_operations_do() {
    let mut cfg = config();
    let key = "web-test-key-0123456789";
    cfg.access = AccessConfig {
        keys: Some(HashMap::from([(key.to_string(), "web".to_string())])),
        rate_limit: None,
        cors_origins: vec![],
    };
    let s = start(cfg).await;
    for a in ASSETS {
        assert_eq!(s.get(a.path).await.status(), 200, "{}", a.path);
    }
    let body = json!({"image": data(ASSETS.iter().find(|a| a.path.ends_with("home.jpg")).unwrap().bytes), "sigma": 1.0});
    problem(s.post("/v1/filter/gaussian", &body).await, 401).await;
    s.stop().await;
}

#[tokio::test]
async fn every_bundled_sample_is_an_image_the_service_takes() {
    let s = start(config()).await;
    for a in ASSETS
        .iter()
        .filter(|a| a.path.starts_with("/web/samples/"))
    {
        let r = s
            .post(
                "/v1/filter/gaussian",
                &json!({"image": data(a.bytes), "sigma": 1.0}),
            )
            .await;
        assert_eq!(r.status(), 200, "{}", a.path);
    }
    // The stereo and flow pairs run as the playground sends them.
    let get = |name: &str| {
        data(
            ASSETS
                .iter()
                .find(|a| a.path.ends_with(name))
                .unwrap()
                .bytes,
        )
    };
    let r = s
        .post(
            "/v1/stereo/disparity",
            &json!({"left": get("teddy-left.jpg"), "right": get("teddy-right.jpg"), "max_disparity": 32}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    let (w, h, c, d) = decode_output(&v["disparity"]);
    assert_eq!((w, h, c), (225, 187, 1));
    let valid: Vec<f32> = d.into_iter().filter(|x| x.is_finite()).collect();
    let mean = valid.iter().sum::<f32>() / valid.len() as f32;
    println!(
        "teddy sample: mean disparity {mean:.2} px over {} pixels",
        valid.len()
    );
    // Teddy at half size: disparities about 6 to 30 px.
    assert!((5.0..30.0).contains(&mean), "{mean}");
    let r = s
        .post(
            "/v1/flow/dense",
            &json!({"frame1": get("rubberwhale-10.jpg"), "frame2": get("rubberwhale-11.jpg"), "method": "fast"}),
        )
        .await;
    assert_eq!(r.status(), 200);
    s.stop().await;
}
