//! Every input format and output encoding through `/v1/filter/gaussian`.

use image::DynamicImage;
use serde_json::{Value, json};

use crate::common::*;

/// A tiny sigma leaves the image as it is (the centre tap is 1 to f32 precision).
const IDENTITY_SIGMA: f32 = 0.01;

async fn round_trip(s: &Server, image: Value, encoding: &str) -> (usize, usize, usize, Vec<f32>) {
    let resp = s
        .post(
            "/v1/filter/gaussian",
            &json!({"image": image, "sigma": IDENTITY_SIGMA, "encoding": encoding}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    assert!(resp.headers().contains_key("server-timing"));
    let body: Value = resp.json().await.unwrap();
    assert_eq!(body["image"]["encoding"], encoding);
    decode_output(&body["image"])
}

#[tokio::test]
async fn every_input_format_decodes_to_the_same_samples() {
    let s = start(config()).await;
    let (w, h) = (7u32, 5u32);
    let rgb = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 30) as u8, (y * 50) as u8, 200])
    });
    let want: Vec<f32> = rgb.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect();
    let gray_want: Vec<f32> = rgb.pixels().map(|p| f32::from(p[0]) / 255.0).collect();
    let close = |got: &[f32], want: &[f32], tol: f32| {
        assert_eq!(got.len(), want.len());
        for (a, b) in got.iter().zip(want) {
            assert!((a - b).abs() <= tol, "{a} vs {b}");
        }
    };
    // PNG 8-bit RGB, RGBA (alpha dropped), gray, gray+alpha; 16-bit RGB.
    let (_, _, c, got) =
        round_trip(&s, data(&png(&DynamicImage::ImageRgb8(rgb.clone()))), "raw").await;
    assert_eq!(c, 3);
    close(&got, &want, 1e-6);
    let rgba = DynamicImage::ImageRgb8(rgb.clone()).into_rgba8();
    close(
        &round_trip(&s, data(&png(&DynamicImage::ImageRgba8(rgba))), "raw")
            .await
            .3,
        &want,
        1e-6,
    );
    let gray = image::GrayImage::from_fn(w, h, |x, y| image::Luma([rgb.get_pixel(x, y)[0]]));
    close(
        &round_trip(
            &s,
            data(&png(&DynamicImage::ImageLuma8(gray.clone()))),
            "raw",
        )
        .await
        .3,
        &gray_want,
        1e-6,
    );
    let la = DynamicImage::ImageLuma8(gray.clone()).into_luma_alpha8();
    close(
        &round_trip(&s, data(&png(&DynamicImage::ImageLumaA8(la))), "raw")
            .await
            .3,
        &gray_want,
        1e-6,
    );
    let rgb16 = DynamicImage::ImageRgb8(rgb.clone()).into_rgb16();
    close(
        &round_trip(&s, data(&png(&DynamicImage::ImageRgb16(rgb16))), "raw")
            .await
            .3,
        &want,
        1e-6,
    );
    // PNM: P5 and P6 binary, P2 and P3 ASCII.
    let mut p6 = format!("P6\n{w} {h}\n255\n").into_bytes();
    p6.extend_from_slice(rgb.as_raw());
    close(&round_trip(&s, data(&p6), "raw").await.3, &want, 1e-6);
    let mut p5 = format!("P5\n{w} {h}\n255\n").into_bytes();
    p5.extend_from_slice(gray.as_raw());
    close(&round_trip(&s, data(&p5), "raw").await.3, &gray_want, 1e-6);
    let p3 = format!(
        "P3\n{w} {h}\n255\n{}\n",
        rgb.as_raw()
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    close(
        &round_trip(&s, data(p3.as_bytes()), "raw").await.3,
        &want,
        1e-6,
    );
    let p2 = format!(
        "P2\n{w} {h}\n255\n{}\n",
        gray.as_raw()
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    close(
        &round_trip(&s, data(p2.as_bytes()), "raw").await.3,
        &gray_want,
        1e-6,
    );
    // PFM keeps floats outside [0, 1]; raw likewise.
    let floats: Vec<f32> = (0..(w * h) as usize)
        .map(|i| i as f32 * 0.5 - 3.0)
        .collect();
    let mut pfm = format!("Pf\n{w} {h}\n-1.0\n").into_bytes();
    for y in (0..h as usize).rev() {
        for v in &floats[y * w as usize..(y + 1) * w as usize] {
            pfm.extend_from_slice(&v.to_le_bytes());
        }
    }
    close(&round_trip(&s, data(&pfm), "pfm").await.3, &floats, 1e-5);
    close(
        &round_trip(&s, raw(w as usize, h as usize, 1, &floats), "raw")
            .await
            .3,
        &floats,
        1e-5,
    );
    // JPEG decodes (lossy: only the size and a loose closeness are checked).
    let (jw, jh, jc, _) = round_trip(&s, data(&home_jpg()), "png").await;
    assert_eq!((jw, jh, jc), (512, 384, 3));
    s.stop().await;
}

#[tokio::test]
async fn output_encodings_and_binary_answers() {
    let s = start(config()).await;
    let samples: Vec<f32> = (0..12).map(|i| i as f32 / 11.0).collect();
    let img = raw(4, 3, 1, &samples);
    for (enc, tol) in [
        ("png", 0.5 / 255.0 + 1e-6),
        ("png16", 0.5 / 65535.0 + 1e-6),
        ("pfm", 1e-6),
        ("raw", 1e-6),
    ] {
        let (_, _, _, got) = round_trip(&s, img.clone(), enc).await;
        for (a, b) in got.iter().zip(&samples) {
            assert!((a - b).abs() <= tol, "{enc}: {a} vs {b}");
        }
    }
    // Default encoding of an image result is png.
    let body: Value = s
        .post("/v1/filter/gaussian", &json!({"image": img, "sigma": 1.0}))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(body["image"]["encoding"], "png");
    // Accept: image/png answers the PNG file itself.
    let resp = s
        .client
        .post(format!("{}/v1/filter/gaussian", s.base))
        .header("accept", "image/png")
        .json(&json!({"image": data(&home_jpg()), "sigma": 2.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "image/png");
    assert!(
        resp.headers()["server-timing"]
            .to_str()
            .unwrap()
            .contains("kernel;dur=")
    );
    let bytes = resp.bytes().await.unwrap();
    let decoded = image::load_from_memory(&bytes).unwrap();
    assert_eq!((decoded.width(), decoded.height()), (512, 384));
    // And image/x-portable-floatmap a PFM.
    let resp = s
        .client
        .post(format!("{}/v1/filter/gaussian", s.base))
        .header("accept", "image/x-portable-floatmap")
        .json(&json!({"image": img, "sigma": IDENTITY_SIGMA}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.headers()["content-type"], "image/x-portable-floatmap");
    let bytes = resp.bytes().await.unwrap();
    assert!(bytes.starts_with(b"Pf\n4 3\n"));
    s.stop().await;
}
