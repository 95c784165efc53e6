//! Binary image bodies: `POST /v1/<family>/<op>` with `Content-Type: image/...` and the other
//! fields in the query string answer exactly what the JSON form answers; `Accept: image/png`
//! returns the image itself; operations without a single required `image` refuse them (415).

use base64::Engine as _;
use fovea::http::codec::B64;
use image::DynamicImage;
use serde_json::{Map, Value, json};

use crate::common::*;

/// POSTs `file` as `content_type` to `path?query`.
async fn post_file(
    s: &Server,
    path: &str,
    query: &str,
    content_type: &str,
    file: &[u8],
    accept: Option<&str>,
) -> reqwest::Response {
    let sep = if query.is_empty() { "" } else { "?" };
    let mut req = s
        .client
        .post(format!("{}{path}{sep}{query}", s.base))
        .header("content-type", content_type)
        .body(file.to_vec());
    if let Some(a) = accept {
        req = req.header("accept", a);
    }
    req.send().await.unwrap()
}

fn rgb(w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([
            (x * 7 % 256) as u8,
            (y * 11 % 256) as u8,
            ((x + y) * 5 % 256) as u8,
        ])
    })
}

/// `v` without the timings some answers carry (`ms`, `*_ms`), which differ run to run.
/// Whether two answers are equal, numbers to a relative 1e-5: a model's second call of a shape
/// runs its concrete plan (src/infer: the plan cache), whose kernels round differently from the
/// symbolic plan's first call in the last bits.
fn same_answer(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            x == y || (x - y).abs() <= 1e-5 * x.abs().max(y.abs())
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, v)| y.get(k).is_some_and(|w| same_answer(v, w)))
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(v, w)| same_answer(v, w))
        }
        _ => a == b,
    }
}

fn untimed(mut v: Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.retain(|k, _| k != "ms" && !k.ends_with("_ms"));
                m.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

#[tokio::test]
async fn every_operation_with_one_image_answers_the_binary_form_as_the_json_form() {
    let s = start(config()).await;
    let ops: Value = s.get("/v1/ops").await.json().await.unwrap();
    let mut tried = 0;
    for op in fovea::http::operations() {
        let listed = ops["operations"]
            .as_array()
            .unwrap()
            .iter()
            .find(|o| o["path"] == op.path)
            .unwrap();
        assert_eq!(listed["binary_body"], op.binary_body, "{}", op.path);
        let mut fields: Map<String, Value> = op.example.as_object().unwrap().clone();
        let Some(file) = fields
            .get("image")
            .and_then(|i| i["data"].as_str())
            .map(|d| B64.decode(d).unwrap())
        else {
            continue;
        };
        // Path parameters (`/v1/infer/{model}`) take their documented examples.
        let path = op.example_path();
        let path = path.as_str();
        if !op.binary_body {
            let resp = post_file(&s, path, "", "image/png", &file, None).await;
            problem(resp, 415).await;
            continue;
        }
        fields.remove("image");
        let query = fovea::loadtest::binary_query(&fields);
        let want = s.post(path, &op.example).await;
        assert_eq!(want.status(), 200, "{path}");
        let want: Value = want.json().await.unwrap();
        let got = post_file(&s, path, &query, "image/png", &file, None).await;
        assert_eq!(got.status(), 200, "{path}?{query}");
        let got: Value = got.json().await.unwrap();
        let (got, want) = (untimed(got), untimed(want));
        assert!(
            same_answer(&got, &want),
            "{path}?{query}: {got} against {want}"
        );
        tried += 1;
    }
    assert!(tried >= 30, "only {tried} operations take a binary body");
    s.stop().await;
}

#[tokio::test]
async fn png_jpeg_pnm_and_pfm_bodies_decode_like_their_json_forms() {
    let s = start(config()).await;
    let img = DynamicImage::ImageRgb8(rgb(23, 17));
    let mut pnm = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut pnm), image::ImageFormat::Pnm)
        .unwrap();
    let mut jpeg = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut jpeg),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    // PFM: bottom-to-top rows, little-endian (negative scale).
    let (w, h) = (5usize, 3usize);
    let mut pfm = format!("PF\n{w} {h}\n-1.0\n").into_bytes();
    for y in (0..h).rev() {
        for x in 0..w {
            for c in 0..3 {
                pfm.extend_from_slice(&((x * 3 + y * 7 + c) as f32 * 0.25 - 1.0).to_le_bytes());
            }
        }
    }
    let cases: [(&str, Vec<u8>); 4] = [
        ("image/png", png(&img)),
        ("image/jpeg", jpeg),
        ("image/x-portable-anymap", pnm),
        ("image/x-pfm", pfm),
    ];
    for (ctype, file) in cases {
        let want = s
            .post(
                "/v1/filter/gaussian",
                &json!({"image": data(&file), "sigma": 1.5, "padding": "reflect", "encoding": "raw"}),
            )
            .await;
        assert_eq!(want.status(), 200, "{ctype}");
        let want: Value = want.json().await.unwrap();
        let resp = post_file(
            &s,
            "/v1/filter/gaussian",
            "sigma=1.5&padding=reflect&encoding=raw",
            ctype,
            &file,
            None,
        )
        .await;
        assert_eq!(resp.status(), 200, "{ctype}");
        assert!(resp.headers().contains_key("server-timing"));
        let got: Value = resp.json().await.unwrap();
        assert_eq!(got, want, "{ctype}");
    }
    s.stop().await;
}

#[tokio::test]
async fn accept_png_answers_the_image_itself() {
    let s = start(config()).await;
    let file = png(&DynamicImage::ImageRgb8(rgb(40, 30)));
    let want: Value = s
        .post(
            "/v1/filter/gaussian",
            &json!({"image": data(&file), "sigma": 2.0}),
        )
        .await
        .json()
        .await
        .unwrap();
    let resp = post_file(
        &s,
        "/v1/filter/gaussian",
        "sigma=2",
        "image/png",
        &file,
        Some("image/png"),
    )
    .await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "image/png");
    let bytes = resp.bytes().await.unwrap();
    assert_eq!(
        B64.encode(&bytes),
        want["image"]["data"].as_str().unwrap(),
        "the binary answer is the JSON answer's PNG"
    );
    let out = image::load_from_memory(&bytes).unwrap();
    assert_eq!((out.width(), out.height()), (40, 30));
    s.stop().await;
}

#[tokio::test]
async fn accept_pnm_answers_the_png_samples_uncompressed() {
    let s = start(config()).await;
    let img = rgb(40, 30);
    let file = png(&DynamicImage::ImageRgb8(img.clone()));
    let want = post_file(
        &s,
        "/v1/filter/gaussian",
        "sigma=2",
        "image/png",
        &file,
        Some("image/png"),
    )
    .await
    .bytes()
    .await
    .unwrap();
    let want = image::load_from_memory(&want).unwrap().to_rgb8();
    // A P6 body in, a P6 answer out: the same samples as the PNG answer.
    let mut ppm = b"P6\n40 30\n255\n".to_vec();
    ppm.extend_from_slice(img.as_raw());
    for (ctype, body) in [("image/png", &file), ("image/x-portable-anymap", &ppm)] {
        let resp = post_file(
            &s,
            "/v1/filter/gaussian",
            "sigma=2",
            ctype,
            body,
            Some("image/x-portable-anymap"),
        )
        .await;
        assert_eq!(resp.status(), 200);
        assert_eq!(resp.headers()["content-type"], "image/x-portable-anymap");
        let bytes = resp.bytes().await.unwrap();
        assert!(bytes.starts_with(b"P6\n40 30\n255\n"), "{:?}", &bytes[..12]);
        assert_eq!(
            &bytes[bytes.len() - 40 * 30 * 3..],
            want.as_raw().as_slice()
        );
    }
    // Gray in, P5 out; png16 asks for 16-bit samples (maxval 65535).
    let gray = image::GrayImage::from_fn(8, 6, |x, y| image::Luma([(x * 30 + y) as u8]));
    let file = png(&DynamicImage::ImageLuma8(gray));
    let resp = post_file(
        &s,
        "/v1/filter/gaussian",
        "sigma=1&encoding=png16",
        "image/png",
        &file,
        Some("image/x-portable-graymap"),
    )
    .await;
    assert_eq!(resp.status(), 200);
    let bytes = resp.bytes().await.unwrap();
    assert!(bytes.starts_with(b"P5\n8 6\n65535\n"));
    assert_eq!(bytes.len(), b"P5\n8 6\n65535\n".len() + 8 * 6 * 2);
    s.stop().await;
}

#[tokio::test]
async fn arrays_and_objects_travel_as_json_text_in_the_query() {
    let s = start(config()).await;
    let file = png(&DynamicImage::ImageRgb8(rgb(12, 9)));
    let kernel = json!([[0.0, 1.0, 0.0], [1.0, -4.0, 1.0], [0.0, 1.0, 0.0]]);
    let want: Value = s
        .post(
            "/v1/filter/convolve",
            &json!({"image": data(&file), "kernel": kernel, "encoding": "raw"}),
        )
        .await
        .json()
        .await
        .unwrap();
    let mut fields = Map::new();
    fields.insert("kernel".into(), kernel);
    fields.insert("encoding".into(), json!("raw"));
    let query = fovea::loadtest::binary_query(&fields);
    let resp = post_file(&s, "/v1/filter/convolve", &query, "image/png", &file, None).await;
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.json::<Value>().await.unwrap(), want);
    s.stop().await;
}

#[tokio::test]
async fn bad_binary_requests_are_problems_naming_the_field() {
    let s = start(config()).await;
    let file = png(&DynamicImage::ImageRgb8(rgb(12, 9)));
    let g = "/v1/filter/gaussian";
    // A required field missing from the query.
    let p = problem(post_file(&s, g, "", "image/png", &file, None).await, 422).await;
    assert!(fields(&p).contains(&"sigma".to_string()), "{p}");
    // Wrong types and ranges, unknown fields, repeats, the image in the query.
    for (query, field) in [
        ("sigma=abc", "sigma"),
        ("sigma=-1", "sigma"),
        ("sigma=1&padding=sideways", "padding"),
        ("sigma=1&bogus=3", "bogus"),
        ("sigma=1&sigma=2", "sigma"),
        ("sigma=1&image=x", "image"),
        ("sigma=1&encoding=gif", "encoding"),
    ] {
        let p = problem(post_file(&s, g, query, "image/png", &file, None).await, 422).await;
        assert!(fields(&p).iter().any(|f| f.contains(field)), "{query}: {p}");
    }
    // Bad percent-encoding, and a body that is not the image it says it is.
    problem(
        post_file(&s, g, "sigma=%zz", "image/png", &file, None).await,
        400,
    )
    .await;
    problem(
        post_file(&s, g, "sigma=1", "image/png", b"not a png", None).await,
        400,
    )
    .await;
    let truncated = &file[..file.len() / 2];
    problem(
        post_file(&s, g, "sigma=1", "image/png", truncated, None).await,
        400,
    )
    .await;
    // A JSON body cannot name the body's file.
    let resp = s
        .post(
            g,
            &json!({"image": {"data": "\u{0}binary-body"}, "sigma": 1.0}),
        )
        .await;
    assert_eq!(resp.status(), 400);
    // Other media types, and an operation with two images.
    problem(
        post_file(&s, g, "sigma=1", "image/gif", &file, None).await,
        415,
    )
    .await;
    problem(
        post_file(&s, "/v1/stereo/disparity", "", "image/png", &file, None).await,
        415,
    )
    .await;
    // A file declaring a pixel bomb is refused before it is decoded.
    let mut bomb = file.clone();
    bomb[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    bomb[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let resp = post_file(&s, g, "sigma=1", "image/png", &bomb, None).await;
    assert!(
        [400, 413, 422].contains(&resp.status().as_u16()),
        "{}",
        resp.status()
    );
    s.stop().await;
}
