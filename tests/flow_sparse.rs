//! Sparse pyramidal Lucas-Kanade on RubberWhale corners against OpenCV's
//! `calcOpticalFlowPyrLK` (21x21, 3 levels) on the same points, both scored against the
//! Middlebury ground truth. Fixture: tests/data/middlebury-flow/rubberwhale_lk.csv, made by
//! bench/make_flow_fixture.py.

mod common;

use fovea::kernels::Stop;
use fovea::kernels::flow::{FeatureParams, SparseLkParams, good_features, read_flo, sparse_lk};

struct Fixture {
    points: Vec<[f32; 2]>,
    cv_status: Vec<bool>,
    cv_pos: Vec<[f32; 2]>,
}

fn fixture() -> Fixture {
    let path = common::data("middlebury-flow/rubberwhale_lk.csv");
    let text = std::fs::read_to_string(path).unwrap();
    let mut f = Fixture {
        points: vec![],
        cv_status: vec![],
        cv_pos: vec![],
    };
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('x'))
    {
        let v: Vec<f32> = line.split(',').map(|s| s.parse().unwrap()).collect();
        f.points.push([v[0], v[1]]);
        f.cv_status.push(v[2] != 0.0);
        f.cv_pos.push([v[3], v[4]]);
    }
    f
}

#[test]
fn sparse_lk_matches_opencv_on_rubberwhale_corners() {
    let (f1, f2) = common::flow_frames("RubberWhale");
    let flo = common::data("middlebury-flow/RubberWhale/flow10.flo");
    let gt = read_flo(&std::fs::read(flo).unwrap()).unwrap();
    let fx = fixture();
    assert!(fx.points.len() >= 100);
    let params = SparseLkParams {
        window: 21,
        levels: 3,
        ..SparseLkParams::default()
    };
    let ours = sparse_lk(&f1, &f2, &fx.points, &params, Stop::never()).unwrap();
    // Error of a track against the ground truth at the (integer) corner; None when unknown.
    let err = |p: [f32; 2], q: [f32; 2]| {
        let (x, y) = (p[0].round() as usize, p[1].round() as usize);
        let (gu, gv) = (gt.get(x, y, 0), gt.get(x, y, 1));
        (gu.abs() < 1e9 && gv.abs() < 1e9)
            .then(|| ((q[0] - p[0] - gu).hypot(q[1] - p[1] - gv)) as f64)
    };
    let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    let cv: Vec<f64> = (0..fx.points.len())
        .filter(|&i| fx.cv_status[i])
        .filter_map(|i| err(fx.points[i], fx.cv_pos[i]))
        .collect();
    let us: Vec<f64> = (0..fx.points.len())
        .filter(|&i| ours[i].found)
        .filter_map(|i| err(fx.points[i], ours[i].position))
        .collect();
    let both: Vec<usize> = (0..fx.points.len())
        .filter(|&i| fx.cv_status[i] && ours[i].found && err(fx.points[i], fx.cv_pos[i]).is_some())
        .collect();
    let cv_both = mean(
        &both
            .iter()
            .map(|&i| err(fx.points[i], fx.cv_pos[i]).unwrap())
            .collect::<Vec<_>>(),
    );
    let us_both = mean(
        &both
            .iter()
            .map(|&i| err(fx.points[i], ours[i].position).unwrap())
            .collect::<Vec<_>>(),
    );
    println!(
        "points {}: OpenCV tracked {} mean err {:.4}; ours tracked {} mean err {:.4}; on {} common: {:.4} vs {:.4}",
        fx.points.len(),
        cv.len(),
        mean(&cv),
        us.len(),
        mean(&us),
        both.len(),
        cv_both,
        us_both
    );
    assert!(
        us.len() as f64 >= 0.9 * cv.len() as f64,
        "tracked {} of OpenCV's {}",
        us.len(),
        cv.len()
    );
    assert!(
        mean(&us) <= 1.05 * mean(&cv),
        "mean error {:.4} vs OpenCV {:.4}",
        mean(&us),
        mean(&cv)
    );
    assert!(
        us_both <= 1.05 * cv_both,
        "common-point error {us_both:.4} vs OpenCV {cv_both:.4}"
    );
}

#[test]
fn good_features_agree_with_opencv_corners() {
    let (f1, _) = common::flow_frames("RubberWhale");
    let ours = good_features(&f1, &FeatureParams::default()).unwrap();
    let cv = fixture().points;
    let near = cv
        .iter()
        .filter(|c| {
            ours.iter()
                .any(|p| (p[0] - c[0]).abs() <= 1.0 && (p[1] - c[1]).abs() <= 1.0)
        })
        .count();
    println!(
        "good_features: ours {}, OpenCV {}, OpenCV corners within 1 px of ours {near}",
        ours.len(),
        cv.len()
    );
    assert!(ours.len() == cv.len());
    assert!(near as f64 >= 0.8 * cv.len() as f64);
}
