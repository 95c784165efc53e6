//! Shading routes through the wire: photometric stereo of a rendered sphere (normals, albedo,
//! depth, pictures, PLY), render round trip, chrome-ball calibration, and the 422s of issue 15's
//! degenerate inputs, each naming its field.

use base64::Engine as _;
use fovea::http::codec::B64;
use fovea::kernels::Image;
use fovea::kernels::shading::render_lambertian;
use serde_json::{Value, json};

use crate::common::*;

const W: usize = 48;
const R: f64 = 20.0;

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / n)
}

fn lights() -> Vec<[f64; 3]> {
    vec![
        unit([0.3, 0.2, 1.0]),
        unit([-0.4, 0.3, 1.0]),
        unit([0.1, -0.5, 1.0]),
        unit([0.5, -0.2, 0.9]),
    ]
}

/// Normals of a sphere of radius `R` centred in a `W x W` image (NaN outside).
fn sphere() -> Image {
    let c = (W as f64 - 1.0) / 2.0;
    Image::from_fn(W, W, 3, |x, y, k| {
        let (dx, dy) = (x as f64 - c, y as f64 - c);
        let d2 = (dx * dx + dy * dy) / (R * R);
        if d2 < 1.0 {
            [dx / R, -dy / R, (1.0 - d2).sqrt()][k] as f32
        } else {
            f32::NAN
        }
    })
}

fn images(normals: &Image, albedo: f32) -> Vec<Value> {
    let a = Image::filled(W, W, 1, albedo);
    lights()
        .iter()
        .map(|&l| {
            let img = render_lambertian(normals, Some(&a), l).unwrap();
            raw(W, W, 1, img.data())
        })
        .collect()
}

fn mask(normals: &Image) -> Value {
    let m: Vec<f32> = normals
        .data()
        .chunks(3)
        .map(|n| if n[0].is_finite() { 1.0 } else { 0.0 })
        .collect();
    raw(W, W, 1, &m)
}

#[tokio::test]
async fn photometric_stereo_recovers_a_rendered_sphere() {
    let s = start(config()).await;
    let n = sphere();
    let body = json!({"images": images(&n, 0.7), "lights": lights(), "mask": mask(&n), "pictures": true, "ply": "ascii"});
    let resp = s.post("/v1/shading/photometric-stereo", &body).await;
    assert_eq!(resp.status(), 200);
    assert!(
        resp.headers()["server-timing"]
            .to_str()
            .unwrap()
            .contains("kernel;dur=")
    );
    let v: Value = resp.json().await.unwrap();
    // API.md: normals raw with 3 channels, albedo, depth raw.
    assert_eq!(v["normals"]["encoding"], "raw");
    assert_eq!(v["depth"]["encoding"], "raw");
    let (w, h, c, normals) = decode_output(&v["normals"]);
    assert_eq!((w, h, c), (W, W, 3));
    let (_, _, _, albedo) = decode_output(&v["albedo"]);
    let (_, _, _, depth) = decode_output(&v["depth"]);
    let mut worst = 0.0f64;
    let mut lit = 0;
    for p in 0..W * W {
        let truth = &n.data()[3 * p..3 * p + 3];
        if truth[0].is_nan() {
            assert!(normals[3 * p].is_nan() && depth[p].is_nan());
            continue;
        }
        if normals[3 * p].is_finite() {
            lit += 1;
            let d: f64 = (0..3)
                .map(|i| f64::from(normals[3 * p + i] * truth[i]))
                .sum();
            worst = worst.max(d.clamp(-1.0, 1.0).acos().to_degrees());
            assert!((albedo[p] - 0.7).abs() < 1e-3);
        }
    }
    assert!(worst < 0.1, "{worst}");
    assert!(lit > 1000, "{lit}");
    // Depth: a sphere cap, highest at the centre (y up, z towards the camera).
    let centre = depth[(W / 2) * W + W / 2];
    let rim = depth[(W / 2) * W + W / 2 + 15];
    assert!(centre > rim + 5.0, "{centre} {rim}");
    assert_eq!(v["normals_picture"]["channels"], 3);
    assert_eq!(v["depth_picture"]["encoding"], "png");
    assert!(
        v["ply"]
            .as_str()
            .unwrap()
            .starts_with("ply\nformat ascii 1.0\n")
    );
    assert!(v["iterations"].as_u64().unwrap() > 0);
    // Without integration there is no depth; Frankot-Chellappa gives one too; binary PLY.
    let body = json!({"images": images(&n, 0.7), "lights": lights(), "integrate": "none"});
    let v: Value = s
        .post("/v1/shading/photometric-stereo", &body)
        .await
        .json()
        .await
        .unwrap();
    assert!(v.get("depth").is_none() && v.get("ply").is_none());
    // Plain least squares (robust_scale 0) is as exact on Lambertian samples.
    let body = json!({"images": images(&n, 0.7), "lights": lights(), "integrate": "none", "robust_scale": 0.0});
    let v: Value = s
        .post("/v1/shading/photometric-stereo", &body)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, plain) = decode_output(&v["normals"]);
    let same = (0..W * W * 3)
        .filter(|&i| plain[i].is_finite() && normals[i].is_finite())
        .all(|i| (plain[i] - normals[i]).abs() < 1e-3);
    assert!(same);
    let body = json!({"images": images(&n, 0.7), "lights": lights(), "mask": mask(&n), "integrate": "frankot-chellappa", "ply": "binary"});
    let v: Value = s
        .post("/v1/shading/photometric-stereo", &body)
        .await
        .json()
        .await
        .unwrap();
    let ply = B64.decode(v["ply"].as_str().unwrap()).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    assert!(v.get("iterations").is_none());
    // Accept: image/png returns the normals picture.
    let resp = s
        .client
        .post(format!("{}/v1/shading/photometric-stereo", s.base))
        .header("accept", "image/png")
        .json(&json!({"images": images(&n, 0.7), "lights": lights()}))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.headers()["content-type"], "image/png");
    s.stop().await;
}

#[tokio::test]
async fn degenerate_photometric_input_is_a_422_naming_the_field() {
    let s = start(config()).await;
    let n = sphere();
    let imgs = images(&n, 0.7);
    let l = lights();
    let post = |body: Value| {
        let s = &s;
        async move { problem(s.post("/v1/shading/photometric-stereo", &body).await, 422).await }
    };
    // Fewer than 3 images.
    let p = post(json!({"images": imgs[..2], "lights": l[..2]})).await;
    assert_eq!(fields(&p), ["images"]);
    // Lights count != images count.
    let p = post(json!({"images": imgs, "lights": l[..3]})).await;
    assert_eq!(fields(&p), ["lights"]);
    // Images of different sizes.
    let mut odd = imgs.clone();
    odd[2] = raw(W, W - 1, 1, &vec![0.5; W * (W - 1)]);
    let p = post(json!({"images": odd, "lights": l})).await;
    assert_eq!(fields(&p), ["images[2]"]);
    // A light that is not unit length.
    let mut long = l.clone();
    long[1] = [0.0, 0.0, 1.2];
    let p = post(json!({"images": imgs, "lights": long})).await;
    assert_eq!(fields(&p), ["lights[1]"]);
    assert!(p["errors"][0]["message"].as_str().unwrap().contains("unit"));
    // Coplanar lights (all in the x-z plane).
    let flat = [
        unit([1.0, 0.0, 1.0]),
        unit([-1.0, 0.0, 1.0]),
        [0.0, 0.0, 1.0],
        unit([0.3, 0.0, 1.0]),
    ];
    let p = post(json!({"images": imgs, "lights": flat})).await;
    assert_eq!(fields(&p), ["lights"]);
    assert!(
        p["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("coplanar")
    );
    // A mask of another size.
    let p = post(json!({"images": imgs, "lights": l, "mask": raw(4, 4, 1, &[1.0; 16])})).await;
    assert_eq!(fields(&p), ["mask"]);
    // Thresholds out of range or crossed.
    let p = post(json!({"images": imgs, "lights": l, "shadow": 0.5, "saturation": 0.4})).await;
    assert_eq!(fields(&p), ["shadow"]);
    let p = post(json!({"images": imgs, "lights": l, "max_iterations": 0})).await;
    assert_eq!(fields(&p), ["max_iterations"]);
    let p = post(json!({"images": imgs, "lights": l, "robust_scale": -0.5})).await;
    assert_eq!(fields(&p), ["robust_scale"]);
    let p = post(json!({"images": imgs, "lights": l, "integrate": "none", "ply": "ascii"})).await;
    assert_eq!(fields(&p), ["ply"]);
    s.stop().await;
}

#[tokio::test]
async fn render_round_trips_photometric_stereo_and_calibration_finds_lights() {
    let s = start(config()).await;
    let n = sphere();
    let l = lights();
    // Render the sphere's normals, then solve them back.
    let body = json!({"normals": raw(W, W, 3, n.data()), "lights": l, "encoding": "raw"});
    let v: Value = s
        .post("/v1/shading/render", &body)
        .await
        .json()
        .await
        .unwrap();
    let rendered: Vec<Value> = v["images"].as_array().unwrap().clone();
    assert_eq!(rendered.len(), 4);
    let imgs: Vec<Value> = rendered
        .iter()
        .map(|i| {
            let (w, h, c, d) = decode_output(i);
            raw(w, h, c, &d)
        })
        .collect();
    let v: Value = s
        .post(
            "/v1/shading/photometric-stereo",
            &json!({"images": imgs, "lights": l, "integrate": "none"}),
        )
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, albedo) = decode_output(&v["albedo"]);
    let c = (W / 2) * W + W / 2;
    assert!((albedo[c] - 1.0).abs() < 1e-3, "{}", albedo[c]);
    // From depth: a plane facing the camera renders l_z everywhere.
    let body =
        json!({"depth": raw(8, 8, 1, &[3.0; 64]), "lights": [[0.6, 0.0, 0.8]], "encoding": "raw"});
    let v: Value = s
        .post("/v1/shading/render", &body)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, d) = decode_output(&v["images"][0]);
    assert!(d.iter().all(|&x| (x - 0.8).abs() < 1e-5));
    let p = problem(
        s.post("/v1/shading/render", &json!({"lights": [[0.0, 0.0, 1.0]]}))
            .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["normals"]);
    let p = problem(
        s.post(
            "/v1/shading/render",
            &json!({"depth": raw(8, 8, 1, &[3.0; 64]), "lights": [[0.0, 0.0, 2.0]]}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["lights[0]"]);
    // Calibration: highlights placed where the normal bisects each light and the view.
    let (cx, cy, r) = (30.0f64, 28.0f64, 22.0f64);
    let balls: Vec<Value> = l
        .iter()
        .map(|l| {
            let h = unit([l[0], l[1], l[2] + 1.0]);
            let (u, v) = (cx + h[0] * r, cy - h[1] * r);
            let img = Image::from_fn(64, 60, 1, |x, y, _| {
                let d2 = (x as f64 - u).powi(2) + (y as f64 - v).powi(2);
                (0.05 + 0.9 * (-d2 / 2.0).exp()) as f32
            });
            raw(64, 60, 1, img.data())
        })
        .collect();
    let v: Value = s
        .post(
            "/v1/shading/calibrate-lights",
            &json!({"images": balls, "center": [cx, cy], "radius": r}),
        )
        .await
        .json()
        .await
        .unwrap();
    for (got, want) in v["lights"].as_array().unwrap().iter().zip(&l) {
        let g: Vec<f64> = got
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let d: f64 = (0..3).map(|i| g[i] * want[i]).sum();
        assert!(
            d.clamp(-1.0, 1.0).acos().to_degrees() < 1.5,
            "{g:?} vs {want:?}"
        );
    }
    let p = problem(
        s.post(
            "/v1/shading/calibrate-lights",
            &json!({"images": balls, "center": [cx, cy]}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["radius"]);
    s.stop().await;
}
