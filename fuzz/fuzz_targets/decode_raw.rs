//! The `raw` image form (`{"raw": base64 of f32 samples, "width", "height", "channels"}`), as
//! [`fovea::http::codec::decode_image_any`] reads it.
//!
//! Input layout: byte 0 = width, byte 1 = height, byte 2 = channels (0 to 255 each, so the
//! geometry checks see zero and out-of-range values), byte 3 = flags; the rest is the payload.
//! Flag bit 0: the payload is the `raw` string itself (bad base64, wrong lengths); else it is
//! base64-encoded first. Bit 1: `data` is sent as well. Bits 2-4: drop `width`, `height` or
//! `channels`. Bit 5: width and height are multiplied by 2^12 (past the pixel limit).
#![no_main]

use base64::Engine as _;
use fovea::http::codec::ImageInput;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let (head, payload) = data.split_at(4);
    let flags = head[3];
    let raw = if flags & 1 != 0 {
        String::from_utf8_lossy(payload).into_owned()
    } else {
        fovea::http::codec::B64.encode(payload)
    };
    let scale = if flags & 32 != 0 { 1 << 12 } else { 1 };
    let input = ImageInput {
        data: (flags & 2 != 0).then(|| "iVBORw0KGgo=".to_string()),
        raw: Some(raw),
        width: (flags & 4 == 0).then_some(u32::from(head[0]) * scale),
        height: (flags & 8 == 0).then_some(u32::from(head[1]) * scale),
        channels: (flags & 16 == 0).then_some(u32::from(head[2])),
    };
    match fovea::http::codec::decode_image_any("image", &input, fovea_fuzz::LIMITS) {
        Ok(img) => {
            fovea_fuzz::check_image(&img, None);
            let n = img.width() * img.height() * img.channels();
            if flags & 1 == 0 {
                assert_eq!(n * 4, payload.len(), "samples decoded from another length");
            }
        }
        Err(e) => fovea_fuzz::check_error(&e),
    }
});
