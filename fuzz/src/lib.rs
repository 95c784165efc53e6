//! What the fuzz targets share: the limits they decode under and the check every answer must
//! pass (a client error, never a 5xx; a decoded image within the pixel limit).

use fovea::http::codec::DecodeLimits;
use fovea::http::error::ApiError;
use fovea::kernels::AnyImage;

/// The pixel limit of the targets: 2^20 (the server's default is larger; a smaller limit keeps
/// each execution short, and the code paths are the same).
pub const LIMITS: DecodeLimits = DecodeLimits {
    max_pixels: 1 << 20,
};

/// Panics (a crash for libFuzzer) when an error is one the server would answer with a 5xx.
pub fn check_error(e: &ApiError) {
    assert!(
        e.status.is_client_error(),
        "{} answered for a client's input: {:?}",
        e.status,
        e
    );
}

/// Runs one file through the server's decoding path: the header sniffing of admission
/// ([`fovea::http::cost::file_dims`], [`fovea::http::cost::Inputs::from_file`]) and
/// [`fovea::http::codec::decode_file_any`]; checks the answer.
pub fn decode_file(bytes: &[u8]) {
    let dims = fovea::http::cost::file_dims(bytes);
    let _ = fovea::http::cost::Inputs::from_file("image", bytes, LIMITS.max_pixels);
    match fovea::http::codec::decode_file_any("image", bytes, LIMITS) {
        Ok(img) => check_image(&img, dims),
        Err(e) => check_error(&e),
    }
}

/// A decoded image is non-empty, within the limit, and no larger than its header said when the
/// admission's sniffer read one (a larger image would slip past the memory estimate).
pub fn check_image(img: &AnyImage, dims: Option<fovea::http::cost::ImageDims>) {
    let (w, h) = (img.width() as u64, img.height() as u64);
    assert!(w > 0 && h > 0, "empty image decoded");
    assert!(
        w * h <= LIMITS.max_pixels,
        "{w} x {h} decoded past the limit"
    );
    if let Some(d) = dims {
        assert!(
            w * h <= d.pixels(),
            "admission read {} x {} but the decoder made {w} x {h}",
            d.width,
            d.height
        );
    }
}

/// `bytes` with `magic` in front unless it already starts with it, so a format's target spends
/// its executions in that format's decoder.
pub fn with_magic(magic: &[u8], bytes: &[u8]) -> Vec<u8> {
    if bytes.starts_with(magic) {
        bytes.to_vec()
    } else {
        [magic, bytes].concat()
    }
}
