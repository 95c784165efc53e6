//! The fuzz targets' entry point (`OpEntry::dry_run`, `fuzz/`): every operation's example
//! parses, is estimated, validated and decoded, and stops at its first kernel; and the inputs
//! fuzzing found, as regressions.

use std::sync::Arc;

use fovea::http::codec::DecodeLimits;
use fovea::http::op::{DryBody, DryRun};

const LIMITS: DecodeLimits = DecodeLimits {
    max_pixels: 1 << 22,
};

#[test]
fn every_example_reaches_its_kernel_in_a_dry_run() {
    let models = Arc::new(fovea::infer::Registry::builtin());
    for op in fovea::http::operations() {
        let body = serde_json::to_vec(&op.example).unwrap();
        match (op.dry_run)(DryBody::Json(&body), LIMITS, 4 << 30, &models) {
            Ok(DryRun::ReachedKernel { estimate } | DryRun::Finished { estimate }) => {
                assert!(estimate > 0, "{}", op.path)
            }
            Err(e) => panic!("{}: {e:?}", op.path),
        }
        // Malformed JSON is a 400, never a 5xx.
        let e = (op.dry_run)(DryBody::Json(b"{\"image\": "), LIMITS, 4 << 30, &models)
            .expect_err(op.path);
        assert_eq!(e.status, 400, "{}", op.path);
    }
}

#[test]
fn binary_dry_run_refuses_what_the_server_refuses() {
    let models = Arc::new(fovea::infer::Registry::builtin());
    let ops = fovea::http::operations();
    let gaussian = ops
        .iter()
        .find(|o| o.path == "/v1/filter/gaussian")
        .unwrap();
    let body = DryBody::File {
        query: "sigma=-1",
        file: b"P5\n2 2\n255\n\x00\x01\x02\x03",
    };
    let e = (gaussian.dry_run)(body, LIMITS, 4 << 30, &models).unwrap_err();
    assert_eq!(e.status, 422);
    let body = DryBody::File {
        query: "sigma=2",
        file: b"P5\n2 2\n255\n\x00\x01\x02\x03",
    };
    assert!(matches!(
        (gaussian.dry_run)(body, LIMITS, 4 << 30, &models),
        Ok(DryRun::ReachedKernel { .. })
    ));
}
