//! Integration tests of the service: a real server on 127.0.0.1:0 driven with reqwest.
//!
//! Modules:
mod access; // API keys (401), per-key rate limits (429), CORS when configured
mod binary; // binary image bodies (Content-Type: image/*, fields in the query) equal the JSON form; 415s, 422s
mod calibrate; // /v1/calibrate/*: DLT, corners, camera, stereo, rectify (then disparity), undistort, project, focal; deadline; 422s
mod codec; // every input format and output encoding through /v1/filter/gaussian
mod common; // the harness: start a server in-process or as the real binary, helpers
mod connections; // slow and many clients: header/body timeouts, connection cap, idle keep-alive, early answers
mod container; // the binary started as docker/Dockerfile starts it: ENV, USER 10001, HEALTHCHECK, STOPSIGNAL
mod contract; // the document's examples run; every documented enum value is accepted, others are 422
mod cost; // cost admission: --max-job-bytes 422, --max-memory waits and 503s, the estimate metric, size caps
mod errors; // 400, 404, 405, 413 (body and pixel bomb), 422 naming fields
mod filter; // the filter routes' answers against the kernels
mod filter_order; // rank, morphology, bilateral, equalize routes against the kernels; 422s
mod forms; // API.md's request forms (footprint object, psf rows, spectrum defaults), readable pictures
mod fourier_restore; // the fourier, restore and color routes against the kernels, 422s
mod fuzz; // the fuzz targets' dry run (every example reaches its kernel) and what fuzzing found
mod geom; // resize, hough-lines, hough-circles routes against their kernels
mod geometry; // /v1/geometry/*: fits, warps, features and matching, stitching, vanishing points, triangulation; 422s
mod infer; // /v2 (Open Inference Protocol: JSON and binary tensors, errors) and /v1/infer, restore cnn
mod limits; // every documented numeric range is the checked one: just outside is a 422, the ends are not refused
mod meta; // /healthz, /readyz, /metrics, /openapi.json (and drift from api/), /v1/ops, request ids
mod pipeline; // /v1/pipeline: chained steps equal the kernels chained; up-front validation
mod pool; // 503 when the queue is full, 504 at the deadline, 500 on a panic, then service again
mod pyramid; // /v1/filter/pyramid (gaussian, laplacian, haar) and exact reconstruction over the wire
mod robust; // every operation with tiny, degenerate and malformed inputs: never a 500
mod segment; // /v1/segment/*: SLIC, graph cut, flood fill, components, superpixel filter vs the kernels; 422s
mod shading; // photometric stereo, render and light calibration through the wire; issue 15's 422s
mod shutdown; // SIGTERM during a job lets it finish; the process exits 0
mod stereo_flow; // stereo and flow routes: synthetic shifts through the wire, .flo in and out
#[path = "../common/mod.rs"]
mod testdata;
mod web; // the playground and reference pages: media types, nothing referenced from elsewhere, open without a key, samples run // tests/common/mod.rs, shared with tests/*.rs and benches: data, noise
