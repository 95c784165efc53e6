//! The image codec: wire image objects to [`Image`] and back.
//!
//! In: `{"data": base64 of a PNG / JPEG / PNM / PFM / Middlebury .flo file}` (format sniffed from
//! the bytes) or
//! `{"raw": base64 of little-endian f32, "width", "height", "channels"}`. 8-bit samples become
//! `v / 255`, 16-bit `v / 65535`, PFM and raw stay as they are; alpha is dropped. The header's
//! dimensions are checked against the pixel limit before any pixel is decoded, so a
//! decompression bomb is refused in the time it takes to read its header.
//!
//! Out: `{"width", "height", "channels", "encoding", "data"}` with encodings `png` (8-bit,
//! clamped to [0, 1]), `png16` (16-bit; label maps carry the label, disparities the KITTI
//! `d * 256` with 0 invalid), `pfm` (bottom-to-top rows, little-endian) and `raw`.

use std::io::Cursor;

use base64::Engine as _;
use base64::engine::{DecodePaddingMode, GeneralPurpose, GeneralPurposeConfig};
use image::{DynamicImage, ImageDecoder};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::kernels::range::Range;
use crate::kernels::{AnyImage, Image, Image8};

/// Base64 (standard alphabet) that accepts input with or without padding.
pub const B64: GeneralPurpose = GeneralPurpose::new(
    &base64::alphabet::STANDARD,
    GeneralPurposeConfig::new().with_decode_padding_mode(DecodePaddingMode::Indifferent),
);

/// Samples per pixel a `raw` image may have.
pub const RAW_CHANNELS: Range = Range::int(1, 4);

/// An input image: exactly one of `data` (an encoded file) or `raw` (+ `width`, `height`,
/// `channels`).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ImageInput {
    /// Base64 of a PNG (8/16-bit gray, gray+alpha, RGB, RGBA), JPEG, PNM (P2/P3/P5/P6) or PFM file.
    #[serde(default)]
    pub data: Option<String>,
    /// Base64 of little-endian f32 samples, row-major, channels interleaved.
    #[serde(default)]
    pub raw: Option<String>,
    /// Columns (with `raw`).
    #[serde(default)]
    pub width: Option<u32>,
    /// Rows (with `raw`).
    #[serde(default)]
    pub height: Option<u32>,
    /// Samples per pixel (with `raw`), 1 to 4.
    #[serde(default)]
    pub channels: Option<u32>,
}

impl utoipa::PartialSchema for ImageInput {
    /// The two forms as a `oneOf` (one object with four optional fields would allow both or
    /// neither): an encoded file, or raw samples with their geometry.
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        let channels = crate::http::limits::FieldLimit::number("channels", RAW_CHANNELS);
        let mut ch = serde_json::json!({"type": "integer", "description": "Samples per pixel."});
        if let Some(o) = ch.as_object_mut() {
            o.extend(channels.keywords());
        }
        // One side can be as long as the whole pixel limit (the other being 1); the served
        // document states the running service's limit (`openapi::set_pixel_limit`).
        let max = crate::http::DEFAULT_MAX_PIXELS;
        let dim = |d: &str| serde_json::json!({"type": "integer", "minimum": 1, "maximum": max, "description": d});
        let v = serde_json::json!({
            "description": "An input image: an encoded file, or raw f32 samples with their geometry.",
            "oneOf": [
                {
                    "title": "file",
                    "type": "object",
                    "properties": {"data": {"type": "string", "contentEncoding": "base64", "description": "Base64 of a PNG (8/16-bit gray, gray+alpha, RGB, RGBA), JPEG, PNM (P2/P3/P5/P6) or PFM file; the format is sniffed."}},
                    "required": ["data"],
                    "additionalProperties": false
                },
                {
                    "title": "raw",
                    "type": "object",
                    "properties": {
                        "raw": {"type": "string", "contentEncoding": "base64", "description": "Base64 of little-endian f32 samples, row-major, channels interleaved."},
                        "width": dim("Columns."),
                        "height": dim("Rows (width x height at most the service's pixel limit)."),
                        "channels": ch
                    },
                    "required": ["raw", "width", "height", "channels"],
                    "additionalProperties": false
                }
            ]
        });
        serde_json::from_value(v).expect("the ImageInput schema is a valid schema")
    }
}

impl ToSchema for ImageInput {
    fn name() -> std::borrow::Cow<'static, str> {
        "ImageInput".into()
    }
}

/// Output encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// 8-bit PNG, values clamped to [0, 1] and scaled by 255 (rounded).
    Png,
    /// 16-bit PNG: values in [0, 1] scaled by 65535; labels as themselves; disparity x 256.
    Png16,
    /// Portable Float Map, bottom-to-top rows, little-endian.
    Pfm,
    /// Base64 of little-endian f32, row-major, channels interleaved.
    Raw,
}

impl Encoding {
    /// The wire name.
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Png => "png",
            Encoding::Png16 => "png16",
            Encoding::Pfm => "pfm",
            Encoding::Raw => "raw",
        }
    }
    /// The media type of the encoded file (for binary answers).
    pub fn media_type(self) -> &'static str {
        match self {
            Encoding::Png | Encoding::Png16 => "image/png",
            Encoding::Pfm => "image/x-portable-floatmap",
            Encoding::Raw => "application/octet-stream",
        }
    }
}

/// What an output image holds, which decides its default encoding, its `png16` scaling, and the
/// picture `Accept: image/png` gets for it.
///
/// JSON answers always carry the samples in the chosen `encoding` (with `png`, float values are
/// clamped to [0, 1], as API.md defines the encoding). A main image asked for as `Accept:
/// image/png` (without an explicit `encoding: png16`) is instead a picture a person can read,
/// never a clamp ([`ImageKind::picture`]):
/// - `Unit`: the values themselves (8-bit);
/// - `Disparity`: the turbo colour map over the [min, max] of the valid (finite) disparities,
///   invalid black; with `encoding: png16`, KITTI's `d * 256` instead;
/// - `Flow`: the Middlebury colour wheel (hue the direction, saturation the magnitude over the
///   largest one), unknown black;
/// - `Normals`: `(n + 1) / 2` as RGB;
/// - `Field`, one channel: a diverging cool-warm map centred on 0 (over `[-m, m]`, `m` the
///   largest `|v|`) when the samples have both signs, else viridis over their [min, max];
///   several channels: each channel min-max normalised (RGB from the first three);
/// - `Labels`: `png16` holding the label itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// Intensities in [0, 1]; default `png`.
    Unit,
    /// Float fields (gradients, depth, spectra, colour coordinates); default `raw`.
    Field,
    /// Integer labels; default `png16`, which stores the label itself.
    Labels,
    /// Disparity in pixels, NaN invalid; default `raw`; `png16` is KITTI's `d * 256`, 0 invalid.
    Disparity,
    /// Optical flow, 2 channels (u, v) in pixels, NaN unknown; default `raw`.
    Flow,
    /// Unit surface normals, 3 channels (x, y, z); default `raw`.
    Normals,
}

impl ImageKind {
    /// The default encoding for this kind.
    pub fn default_encoding(self) -> Encoding {
        match self {
            ImageKind::Unit => Encoding::Png,
            ImageKind::Field | ImageKind::Disparity | ImageKind::Flow | ImageKind::Normals => {
                Encoding::Raw
            }
            ImageKind::Labels => Encoding::Png16,
        }
    }

    /// Whether `Accept: image/png` draws a picture of this kind (see [`ImageKind::picture`])
    /// instead of sending the samples.
    pub fn is_float_field(self) -> bool {
        matches!(
            self,
            ImageKind::Field | ImageKind::Disparity | ImageKind::Flow | ImageKind::Normals
        )
    }

    /// The picture of `img` for a reader: RGB (or gray for `Unit`) in [0, 1], by the rule in
    /// the type's documentation. `Unit` and `Labels` images are returned as they are.
    pub fn picture(self, img: &Image) -> Image {
        use crate::kernels::color::colormap::{
            Colormap, colorize, colorize_field, finite_range, normalize_channels, normals_to_rgb,
        };
        match self {
            ImageKind::Unit | ImageKind::Labels => img.clone(),
            ImageKind::Disparity => match finite_range(img) {
                Some((lo, hi)) => colorize(img, Colormap::Turbo, lo, hi),
                None => Image::zeros(img.width(), img.height(), 3),
            },
            ImageKind::Flow if img.channels() == 2 => {
                crate::kernels::flow::flow_to_color(img, None)
            }
            ImageKind::Normals if img.channels() == 3 => normals_to_rgb(img),
            _ if img.channels() == 1 => colorize_field(img, Colormap::Viridis),
            _ => {
                let n = normalize_channels(img);
                let c = n.channels();
                Image::from_fn(n.width(), n.height(), 3, |x, y, k| {
                    if k < c { n.get(x, y, k) } else { 0.0 }
                })
            }
        }
    }
}

/// An output image.
#[derive(Debug, Clone, Serialize, ToSchema)]
#[schema(example = json!({"width": 640, "height": 480, "channels": 1, "encoding": "png", "data": "iVBORw0KGgo..."}))]
pub struct ImageOutput {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Samples per pixel.
    pub channels: usize,
    /// How `data` is encoded.
    pub encoding: Encoding,
    /// Base64 of the encoded file or raw samples.
    pub data: String,
}

/// Limits applied while decoding.
#[derive(Debug, Clone, Copy)]
pub struct DecodeLimits {
    /// Largest accepted `width * height`.
    pub max_pixels: u64,
}

fn check_pixels(field: &str, w: u64, h: u64, limits: DecodeLimits) -> Result<(), ApiError> {
    if w == 0 || h == 0 {
        return Err(ApiError::invalid(
            field,
            format!("image is empty ({w} x {h})"),
        ));
    }
    let n = w.saturating_mul(h);
    if n > limits.max_pixels {
        return Err(ApiError::too_large(
            field,
            format!(
                "{w} x {h} = {n} pixels exceeds the limit of {} pixels",
                limits.max_pixels
            ),
        ));
    }
    Ok(())
}

/// Decodes a wire image to `f32`; `field` names it in errors (`image`, `left`, `images[2]`).
pub fn decode_image(
    field: &str,
    input: &ImageInput,
    limits: DecodeLimits,
) -> Result<Image, ApiError> {
    decode_image_any(field, input, limits).map(AnyImage::into_f32)
}

/// Decodes a wire image, keeping 8-bit files as bytes.
pub fn decode_image_any(
    field: &str,
    input: &ImageInput,
    limits: DecodeLimits,
) -> Result<AnyImage, ApiError> {
    match (&input.data, &input.raw) {
        (Some(data), None) => {
            if input.width.is_some() || input.height.is_some() || input.channels.is_some() {
                return Err(ApiError::invalid(
                    field,
                    "width, height and channels go with raw, not with data (an encoded file carries its own)",
                ));
            }
            let bytes = B64.decode(data.as_bytes()).map_err(|e| {
                ApiError::bad_request(&format!("{field}.data"), format!("invalid base64: {e}"))
            })?;
            decode_file_any(&format!("{field}.data"), &bytes, limits)
        }
        (None, Some(raw)) => {
            let w = input
                .width
                .ok_or_else(|| ApiError::invalid(&format!("{field}.width"), "required with raw"))?;
            let h = input.height.ok_or_else(|| {
                ApiError::invalid(&format!("{field}.height"), "required with raw")
            })?;
            let c = input.channels.ok_or_else(|| {
                ApiError::invalid(&format!("{field}.channels"), "required with raw")
            })?;
            RAW_CHANNELS.check(format!("{field}.channels"), c)?;
            check_pixels(field, u64::from(w), u64::from(h), limits)?;
            let expected = u64::from(w) * u64::from(h) * u64::from(c) * 4;
            // base64 length is known before decoding: refuse a mismatch without allocating.
            let approx = raw.len() as u64 / 4 * 3;
            if approx > expected + 3 || approx + 3 < expected {
                return Err(ApiError::invalid(
                    &format!("{field}.raw"),
                    format!("holds about {approx} bytes but {w} x {h} x {c} f32 needs {expected}"),
                ));
            }
            let bytes = B64.decode(raw.as_bytes()).map_err(|e| {
                ApiError::bad_request(&format!("{field}.raw"), format!("invalid base64: {e}"))
            })?;
            if bytes.len() as u64 != expected {
                return Err(ApiError::invalid(
                    &format!("{field}.raw"),
                    format!(
                        "holds {} bytes but {w} x {h} x {c} f32 needs {expected}",
                        bytes.len()
                    ),
                ));
            }
            let samples = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            Image::from_vec(w as usize, h as usize, c as usize, samples)
                .map(AnyImage::F32)
                .map_err(|e| ApiError::invalid(field, e.to_string()))
        }
        (Some(_), Some(_)) => Err(ApiError::invalid(
            field,
            "give either data or raw, not both",
        )),
        (None, None) => Err(ApiError::invalid(
            field,
            "an image needs data (an encoded file) or raw samples",
        )),
    }
}

/// Decodes an encoded file (PNG, JPEG, PNM, PFM) to `f32`, sniffing the format from its bytes.
pub fn decode_file(field: &str, bytes: &[u8], limits: DecodeLimits) -> Result<Image, ApiError> {
    decode_file_any(field, bytes, limits).map(AnyImage::into_f32)
}

/// Decodes an encoded file, keeping 8-bit PNG, JPEG and PNM as bytes.
pub fn decode_file_any(
    field: &str,
    bytes: &[u8],
    limits: DecodeLimits,
) -> Result<AnyImage, ApiError> {
    if bytes.starts_with(b"PF") || bytes.starts_with(b"Pf") {
        return decode_pfm(field, bytes, limits).map(AnyImage::F32);
    }
    // Middlebury `.flo` (tag 202021.25 reads "PIEH"): a 2-channel flow field.
    if bytes.starts_with(b"PIEH") && bytes.len() >= 12 {
        let w = i32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        let h = i32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        check_pixels(field, w.max(0) as u64, h.max(0) as u64, limits)?;
        return crate::kernels::flow::read_flo(bytes)
            .map(AnyImage::F32)
            .map_err(|e| ApiError::bad_request(field, format!("invalid .flo: {e}")));
    }
    let format = image::guess_format(bytes)
        .map_err(|_| ApiError::bad_request(field, "not a PNG, JPEG, PNM or PFM file"))?;
    let undecodable =
        |e: image::ImageError| ApiError::bad_request(field, format!("undecodable {format:?}: {e}"));
    // The PNG decoder reads up to the first IDAT before it reports dimensions; the IHDR at a fixed
    // offset is enough to refuse a bomb, even one that is only a header.
    if format == image::ImageFormat::Png && bytes.len() >= 24 && &bytes[12..16] == b"IHDR" {
        let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
        let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
        check_pixels(field, u64::from(w), u64::from(h), limits)?;
    }
    if format == image::ImageFormat::Jpeg && !jpeg_has_end(bytes) {
        return Err(ApiError::bad_request(
            field,
            "truncated JPEG: no end-of-image marker after the last scan",
        ));
    }
    let cursor = Cursor::new(bytes);
    let dynamic = match format {
        image::ImageFormat::Png => {
            let d = image::codecs::png::PngDecoder::new(cursor).map_err(undecodable)?;
            finish_decode(field, d, limits)?
        }
        image::ImageFormat::Jpeg => {
            let d = image::codecs::jpeg::JpegDecoder::new(cursor).map_err(undecodable)?;
            finish_decode(field, d, limits)?
        }
        image::ImageFormat::Pnm => {
            let d = image::codecs::pnm::PnmDecoder::new(cursor).map_err(undecodable)?;
            finish_decode(field, d, limits)?
        }
        other => {
            return Err(ApiError::bad_request(
                field,
                format!("{other:?} is not accepted: send PNG, JPEG, PNM or PFM"),
            ));
        }
    };
    Ok(from_dynamic(dynamic))
}

/// Whether a JPEG has an end-of-image marker (FF D9) after its last start-of-scan (FF DA). The
/// decoder pads a truncated scan with grey instead of failing; this check refuses such files.
fn jpeg_has_end(bytes: &[u8]) -> bool {
    let last_sos = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    let last_eoi = bytes.windows(2).rposition(|w| w == [0xFF, 0xD9]);
    matches!((last_sos, last_eoi), (Some(s), Some(e)) if e > s)
}

fn finish_decode(
    field: &str,
    mut decoder: impl ImageDecoder,
    limits: DecodeLimits,
) -> Result<DynamicImage, ApiError> {
    let (w, h) = decoder.dimensions();
    check_pixels(field, u64::from(w), u64::from(h), limits)?;
    let mut l = image::Limits::default();
    // 16 bytes per pixel covers RGBA16 with room; the pixel check above already bounds it.
    l.max_alloc = Some(limits.max_pixels.saturating_mul(16).max(1 << 20));
    decoder
        .set_limits(l)
        .map_err(|e| ApiError::too_large(field, e.to_string()))?;
    DynamicImage::from_decoder(decoder)
        .map_err(|e| ApiError::bad_request(field, format!("undecodable image: {e}")))
}

/// Converts a decoded file to samples, dropping alpha: 8-bit files stay bytes, others become `f32`
/// (16-bit `v / 65535`).
fn from_dynamic(img: DynamicImage) -> AnyImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let bytes = |c: usize, data: Vec<u8>| {
        AnyImage::U8(
            Image8::from_vec(w, h, c, data).expect("decoder output matches its dimensions"),
        )
    };
    let floats = |c: usize, data: Vec<f32>| {
        AnyImage::F32(
            Image::from_vec(w, h, c, data).expect("decoder output matches its dimensions"),
        )
    };
    let s16 = |v: u16| f32::from(v) / 65535.0;
    let drop_alpha = |raw: Vec<u8>, n: usize| -> Vec<u8> {
        raw.chunks_exact(n)
            .flat_map(|p| p[..n - 1].to_vec())
            .collect()
    };
    match img {
        DynamicImage::ImageLuma8(b) => bytes(1, b.into_raw()),
        DynamicImage::ImageLumaA8(b) => bytes(1, drop_alpha(b.into_raw(), 2)),
        DynamicImage::ImageRgb8(b) => bytes(3, b.into_raw()),
        DynamicImage::ImageRgba8(b) => bytes(3, drop_alpha(b.into_raw(), 4)),
        DynamicImage::ImageLuma16(b) => floats(1, b.into_raw().into_iter().map(s16).collect()),
        DynamicImage::ImageLumaA16(b) => {
            floats(1, b.into_raw().chunks_exact(2).map(|p| s16(p[0])).collect())
        }
        DynamicImage::ImageRgb16(b) => floats(3, b.into_raw().into_iter().map(s16).collect()),
        DynamicImage::ImageRgba16(b) => floats(
            3,
            b.into_raw()
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .map(s16)
                .collect(),
        ),
        DynamicImage::ImageRgb32F(b) => floats(3, b.into_raw()),
        DynamicImage::ImageRgba32F(b) => floats(
            3,
            b.into_raw()
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect(),
        ),
        other => floats(3, other.into_rgb32f().into_raw()),
    }
}

/// Splits off one whitespace-delimited header token of a PNM-style header.
fn pfm_token<'a>(bytes: &'a [u8], pos: &mut usize) -> Option<&'a str> {
    while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    let start = *pos;
    while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    if start == *pos || *pos - start > 32 {
        return None;
    }
    std::str::from_utf8(&bytes[start..*pos]).ok()
}

/// Decodes a Portable Float Map: `PF` (RGB) or `Pf` (gray), `width height`, `scale` (negative:
/// little-endian), one whitespace byte, then rows bottom to top.
pub fn decode_pfm(field: &str, bytes: &[u8], limits: DecodeLimits) -> Result<Image, ApiError> {
    let bad = |m: &str| ApiError::bad_request(field, format!("invalid PFM: {m}"));
    let mut pos = 0;
    let channels = match pfm_token(bytes, &mut pos) {
        Some("PF") => 3,
        Some("Pf") => 1,
        _ => return Err(bad("magic must be PF or Pf")),
    };
    let w: u64 = pfm_token(bytes, &mut pos)
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| bad("width"))?;
    let h: u64 = pfm_token(bytes, &mut pos)
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| bad("height"))?;
    let scale: f32 = pfm_token(bytes, &mut pos)
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| bad("scale"))?;
    if scale == 0.0 || !scale.is_finite() {
        return Err(bad("scale must be a non-zero number"));
    }
    check_pixels(field, w, h, limits)?;
    pos += 1; // the single whitespace byte after the scale
    let (w, h) = (w as usize, h as usize);
    let need = w * h * channels * 4;
    let body = bytes
        .get(pos..)
        .filter(|b| b.len() >= need)
        .ok_or_else(|| bad("truncated pixel data"))?;
    let little = scale < 0.0;
    let mut data = vec![0.0f32; w * h * channels];
    let row_len = w * channels;
    for (file_row, chunk) in body[..need].chunks_exact(row_len * 4).enumerate() {
        let y = h - 1 - file_row;
        for (i, b) in chunk.chunks_exact(4).enumerate() {
            let arr = [b[0], b[1], b[2], b[3]];
            data[y * row_len + i] = if little {
                f32::from_le_bytes(arr)
            } else {
                f32::from_be_bytes(arr)
            };
        }
    }
    Image::from_vec(w, h, channels, data).map_err(|e| bad(&e.to_string()))
}

/// Encodes `img` as a file or raw sample buffer.
pub fn encode_bytes(
    field: &str,
    img: &Image,
    encoding: Encoding,
    kind: ImageKind,
) -> Result<Vec<u8>, ApiError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    match encoding {
        Encoding::Raw => {
            let mut out = Vec::with_capacity(img.data().len() * 4);
            for v in img.data() {
                out.extend_from_slice(&v.to_le_bytes());
            }
            Ok(out)
        }
        Encoding::Pfm => {
            if c != 1 && c != 3 {
                return Err(ApiError::invalid(
                    "encoding",
                    format!("pfm holds 1 or 3 channels; {field} has {c}"),
                ));
            }
            let mut out =
                format!("{}\n{w} {h}\n-1.0\n", if c == 3 { "PF" } else { "Pf" }).into_bytes();
            out.reserve(img.data().len() * 4);
            for y in (0..h).rev() {
                for v in img.row(y) {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Ok(out)
        }
        Encoding::Png | Encoding::Png16 => {
            let color = match (c, encoding) {
                (1, Encoding::Png) => image::ExtendedColorType::L8,
                (3, Encoding::Png) => image::ExtendedColorType::Rgb8,
                (4, Encoding::Png) => image::ExtendedColorType::Rgba8,
                (1, _) => image::ExtendedColorType::L16,
                (3, _) => image::ExtendedColorType::Rgb16,
                (4, _) => image::ExtendedColorType::Rgba16,
                _ => {
                    return Err(ApiError::invalid(
                        "encoding",
                        format!("png holds 1, 3 or 4 channels; {field} has {c}: use raw or pfm"),
                    ));
                }
            };
            let samples: Vec<u8> = if encoding == Encoding::Png {
                img.data().iter().map(|&v| to8(v)).collect()
            } else {
                samples16(img.data(), kind)
            };
            write_png(&samples, w, h, color)
        }
    }
}

/// `f32::round` (half away from zero), bit for bit (checked on every `f32`), without a call
/// to libm: below 2^23 the truncation is the conversion to `i32` and back (the sign kept for
/// -0), above it every float is an integer; `s - trunc(s)` is exact.
#[inline(always)]
fn round(s: f32) -> f32 {
    let t = if s.abs() < 8388608.0 {
        ((s as i32) as f32).copysign(s)
    } else {
        s
    };
    if (s - t).abs() >= 0.5 {
        t + 1f32.copysign(s)
    } else {
        t
    }
}

/// A `png` sample: clamped to [0, 1], scaled by 255, rounded.
#[inline(always)]
fn to8(v: f32) -> u8 {
    round(v.clamp(0.0, 1.0) * 255.0) as u8
}

/// The `png16` samples of `data` ([`to16`]), in native byte order (what the encoder takes),
/// converted by a loop for each kind.
fn samples16(data: &[f32], kind: ImageKind) -> Vec<u8> {
    #[inline(always)]
    fn fill(out: &mut [u8], data: &[f32], f: impl Fn(f32) -> u16) {
        for (o, &v) in out.chunks_exact_mut(2).zip(data) {
            o.copy_from_slice(&f(v).to_ne_bytes());
        }
    }
    let mut out = vec![0u8; data.len() * 2];
    match kind {
        ImageKind::Labels => fill(&mut out, data, |v| to16(v, ImageKind::Labels)),
        ImageKind::Disparity => fill(&mut out, data, |v| to16(v, ImageKind::Disparity)),
        _ => fill(&mut out, data, |v| to16(v, ImageKind::Unit)),
    }
    out
}

/// A `png16` sample: `[0, 1]` scaled by 65535, labels as themselves, disparity `d * 256` (0
/// invalid), rounded and clamped to 16 bits.
#[inline(always)]
fn to16(v: f32, kind: ImageKind) -> u16 {
    let s = match kind {
        ImageKind::Labels => v,
        ImageKind::Disparity if v.is_nan() || v <= 0.0 => 0.0,
        ImageKind::Disparity => v * 256.0,
        ImageKind::Unit | ImageKind::Field | ImageKind::Flow | ImageKind::Normals => {
            v.clamp(0.0, 1.0) * 65535.0
        }
    };
    if s.is_nan() {
        0
    } else {
        round(s).clamp(0.0, 65535.0) as u16
    }
}

/// The media type of a binary PNM answer.
pub const PNM_MEDIA_TYPE: &str = "image/x-portable-anymap";

/// A binary PNM answer (`Accept: image/x-portable-anymap`), uncompressed: `P5` (1 channel) or
/// `P6` (3 channels), `maxval` 255 holding the samples `png` would (8-bit images as they are,
/// floats clamped to [0, 1] and scaled by 255, rounded), or with `png16` `maxval` 65535 holding
/// `png16`'s samples big-endian. Other channel counts are a 422 on `accept`.
pub fn encode_pnm_any(
    field: &str,
    img: &AnyImage,
    encoding: Encoding,
    kind: ImageKind,
) -> Result<Vec<u8>, ApiError> {
    match img {
        AnyImage::U8(i) if encoding != Encoding::Png16 => {
            let mut out = pnm_header(field, i.width(), i.height(), i.channels(), false)?;
            out.extend_from_slice(i.data());
            Ok(out)
        }
        AnyImage::U8(i) => encode_pnm(field, &i.to_f32(), encoding, kind),
        AnyImage::F32(i) => encode_pnm(field, i, encoding, kind),
    }
}

/// [`encode_pnm_any`] for a float image.
pub fn encode_pnm(
    field: &str,
    img: &Image,
    encoding: Encoding,
    kind: ImageKind,
) -> Result<Vec<u8>, ApiError> {
    let deep = encoding == Encoding::Png16;
    let mut out = pnm_header(field, img.width(), img.height(), img.channels(), deep)?;
    if deep {
        out.extend(img.data().iter().flat_map(|&v| to16(v, kind).to_be_bytes()));
    } else {
        out.extend(img.data().iter().map(|&v| to8(v)));
    }
    Ok(out)
}

/// A PNM header (`P5` or `P6`, `maxval` 255 or 65535) with room for the samples.
fn pnm_header(field: &str, w: usize, h: usize, c: usize, deep: bool) -> Result<Vec<u8>, ApiError> {
    let magic = match c {
        1 => "P5",
        3 => "P6",
        _ => {
            return Err(ApiError::invalid(
                "accept",
                format!(
                    "a PNM answer holds 1 or 3 channels; {field} has {c}: ask for image/png or image/x-portable-floatmap"
                ),
            ));
        }
    };
    let header = format!("{magic}\n{w} {h}\n{}\n", if deep { 65535 } else { 255 });
    let mut out = Vec::with_capacity(header.len() + w * h * c * if deep { 2 } else { 1 });
    out.extend_from_slice(header.as_bytes());
    Ok(out)
}

/// A PNG file of `samples` (fast compression, `Sub` filter: encoding is on the request's path).
fn write_png(
    samples: &[u8],
    w: usize,
    h: usize,
    color: image::ExtendedColorType,
) -> Result<Vec<u8>, ApiError> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub)
        .write_image(samples, w as u32, h as u32, color)
        .map_err(|e| {
            ApiError::new(
                axum::http::StatusCode::INTERNAL_SERVER_ERROR,
                format!("png encoder: {e}"),
            )
        })?;
    Ok(out)
}

/// Encodes an 8-bit or float image: bytes go straight into an 8-bit PNG, every other case
/// through [`encode_bytes`] on `k / 255`.
pub fn encode_bytes_any(
    field: &str,
    img: &AnyImage,
    encoding: Encoding,
    kind: ImageKind,
) -> Result<Vec<u8>, ApiError> {
    match (img, encoding) {
        (AnyImage::U8(i), Encoding::Png) if matches!(i.channels(), 1 | 3 | 4) => {
            let color = match i.channels() {
                1 => image::ExtendedColorType::L8,
                3 => image::ExtendedColorType::Rgb8,
                _ => image::ExtendedColorType::Rgba8,
            };
            write_png(i.data(), i.width(), i.height(), color)
        }
        (AnyImage::U8(i), _) => encode_bytes(field, &i.to_f32(), encoding, kind),
        (AnyImage::F32(i), _) => encode_bytes(field, i, encoding, kind),
    }
}

/// Encodes `img` into a wire image object.
pub fn encode_image(
    field: &str,
    img: &Image,
    encoding: Encoding,
    kind: ImageKind,
) -> Result<ImageOutput, ApiError> {
    let bytes = encode_bytes(field, img, encoding, kind)?;
    Ok(wire_image(
        img.width(),
        img.height(),
        img.channels(),
        encoding,
        &bytes,
    ))
}

/// The wire object of an encoded image.
pub fn wire_image(w: usize, h: usize, c: usize, encoding: Encoding, bytes: &[u8]) -> ImageOutput {
    ImageOutput {
        width: w,
        height: h,
        channels: c,
        encoding,
        data: B64.encode(bytes),
    }
}

/// Encodes an 8-bit or float image into a wire image object.
pub fn encode_image_any(
    field: &str,
    img: &AnyImage,
    encoding: Encoding,
    kind: ImageKind,
) -> Result<ImageOutput, ApiError> {
    let bytes = encode_bytes_any(field, img, encoding, kind)?;
    Ok(wire_image(
        img.width(),
        img.height(),
        img.channels(),
        encoding,
        &bytes,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: DecodeLimits = DecodeLimits {
        max_pixels: 1 << 24,
    };

    fn ramp(w: usize, h: usize, c: usize) -> Image {
        Image::from_fn(w, h, c, |x, y, k| {
            ((x * 7 + y * 13 + k * 50) % 256) as f32 / 255.0
        })
    }

    fn round_trip(img: &Image, enc: Encoding) -> Image {
        let out = encode_image("image", img, enc, ImageKind::Unit).unwrap();
        match enc {
            Encoding::Raw => decode_image(
                "image",
                &ImageInput {
                    raw: Some(out.data),
                    width: Some(out.width as u32),
                    height: Some(out.height as u32),
                    channels: Some(out.channels as u32),
                    ..Default::default()
                },
                LIM,
            )
            .unwrap(),
            _ => decode_image(
                "image",
                &ImageInput {
                    data: Some(out.data),
                    ..Default::default()
                },
                LIM,
            )
            .unwrap(),
        }
    }

    #[test]
    fn png_8_bit_round_trips_exactly() {
        for c in [1, 3] {
            let img = ramp(17, 9, c);
            assert_eq!(round_trip(&img, Encoding::Png), img);
        }
    }

    #[test]
    fn png16_raw_and_pfm_round_trip() {
        let img = Image::from_fn(5, 4, 3, |x, y, c| (x * 3 + y * 5 + c) as f32 / 40.0);
        let back = round_trip(&img, Encoding::Png16);
        for (a, b) in img.data().iter().zip(back.data()) {
            assert!((a - b).abs() <= 0.5 / 65535.0 + 1e-7);
        }
        let odd = Image::from_fn(5, 4, 1, |x, y, _| x as f32 - 2.5 * y as f32);
        assert_eq!(round_trip(&odd, Encoding::Pfm), odd);
        let two = Image::from_fn(3, 2, 2, |x, y, c| (x + y + c) as f32 * -1.25);
        assert_eq!(round_trip(&two, Encoding::Raw), two);
    }

    #[test]
    fn rgba_and_gray_alpha_drop_alpha() {
        let mut buf = Vec::new();
        let rgba = image::RgbaImage::from_fn(2, 2, |x, y| {
            image::Rgba([x as u8 * 255, y as u8 * 255, 10, 77])
        });
        DynamicImage::ImageRgba8(rgba)
            .write_to(&mut Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        let img = decode_file("image", &buf, LIM).unwrap();
        assert_eq!(
            (img.channels(), img.get(1, 0, 0), img.get(0, 0, 2)),
            (3, 1.0, 10.0 / 255.0)
        );
        let mut buf = Vec::new();
        let la = image::ImageBuffer::<image::LumaA<u16>, _>::from_fn(3, 1, |x, _| {
            image::LumaA([x as u16 * 1000, 5])
        });
        DynamicImage::ImageLumaA16(la)
            .write_to(&mut Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        let img = decode_file("image", &buf, LIM).unwrap();
        assert_eq!(img.channels(), 1);
        assert!((img.get(2, 0, 0) - 2000.0 / 65535.0).abs() < 1e-7);
    }

    #[test]
    fn pnm_ascii_and_binary_decode() {
        let p2 = b"P2\n3 1\n255\n0 128 255\n";
        let img = decode_file("image", p2, LIM).unwrap();
        assert_eq!(img.data(), &[0.0, 128.0 / 255.0, 1.0]);
        let mut p6 = b"P6\n1 1\n255\n".to_vec();
        p6.extend_from_slice(&[255, 0, 51]);
        let img = decode_file("image", &p6, LIM).unwrap();
        assert_eq!(img.data(), &[1.0, 0.0, 0.2]);
        let p3 = b"P3 1 1 255 10 20 30";
        assert_eq!(decode_file("image", p3, LIM).unwrap().channels(), 3);
    }

    #[test]
    fn pfm_big_endian_and_row_order() {
        // 1 x 2 gray, big-endian (positive scale): file rows bottom to top.
        let mut f = b"Pf\n1 2\n1.0\n".to_vec();
        f.extend_from_slice(&2.0f32.to_be_bytes()); // bottom row (y = 1)
        f.extend_from_slice(&1.0f32.to_be_bytes()); // top row (y = 0)
        let img = decode_file("image", &f, LIM).unwrap();
        assert_eq!(img.data(), &[1.0, 2.0]);
        assert!(decode_file("image", &f[..f.len() - 1], LIM).is_err());
    }

    #[test]
    fn bomb_header_is_refused_before_decoding() {
        // A PNG signature + IHDR claiming 100000 x 100000, no pixel data.
        let png = bomb_png(100_000, 100_000);
        let t = std::time::Instant::now();
        let e = decode_file("image", &png, LIM).unwrap_err();
        assert_eq!(e.status.as_u16(), 413);
        assert!(t.elapsed().as_millis() < 200);
    }

    /// A PNG made of its signature and a valid IHDR chunk only.
    pub(crate) fn bomb_png(w: u32, h: u32) -> Vec<u8> {
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&w.to_be_bytes());
        ihdr.extend_from_slice(&h.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        png.extend_from_slice(&13u32.to_be_bytes());
        let mut chunk = b"IHDR".to_vec();
        chunk.extend_from_slice(&ihdr);
        png.extend_from_slice(&chunk);
        png.extend_from_slice(&crc32(&chunk).to_be_bytes());
        png
    }

    fn crc32(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in data {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    #[test]
    fn garbage_is_a_400_and_raw_checks_size() {
        assert_eq!(
            decode_file("image", b"hello world", LIM)
                .unwrap_err()
                .status
                .as_u16(),
            400
        );
        let truncated = &bomb_png(4, 4);
        assert_eq!(
            decode_file("image", truncated, LIM)
                .unwrap_err()
                .status
                .as_u16(),
            400
        );
        let e = decode_image(
            "image",
            &ImageInput {
                raw: Some(B64.encode([0u8; 8])),
                width: Some(3),
                height: Some(1),
                channels: Some(1),
                ..Default::default()
            },
            LIM,
        )
        .unwrap_err();
        assert_eq!(
            (e.status.as_u16(), e.errors[0].field.as_str()),
            (422, "image.raw")
        );
        let e = decode_image("image", &ImageInput::default(), LIM).unwrap_err();
        assert_eq!(e.status.as_u16(), 422);
    }

    #[test]
    fn fast_rounding_and_samples_equal_the_std_ones() {
        // `round` is `f32::round` bit for bit (checked once on all 2^32 floats; here on a
        // stride of them and the edges).
        let edges = [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            0.49999997,
            -0.49999997,
            1.5,
            2.5,
            -2.5,
            8388607.5,
            8388608.0,
            -8388609.0,
            1e30,
            -1e30,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MIN_POSITIVE,
            65535.5,
            65534.5,
            254.5,
        ];
        let strided = (0..u32::MAX / 4099).map(|k| f32::from_bits(k * 4099));
        let values: Vec<f32> = edges.into_iter().chain(strided).collect();
        for &v in &values {
            if !v.is_nan() {
                assert_eq!(round(v).to_bits(), v.round().to_bits(), "{v:e}");
            }
        }
        let old16 = |v: f32, kind: ImageKind| {
            let s = match kind {
                ImageKind::Labels => v,
                ImageKind::Disparity if v.is_nan() || v <= 0.0 => 0.0,
                ImageKind::Disparity => v * 256.0,
                _ => v.clamp(0.0, 1.0) * 65535.0,
            };
            if s.is_nan() {
                0
            } else {
                s.round().clamp(0.0, 65535.0) as u16
            }
        };
        let mut values = values;
        values.extend([
            f32::NAN,
            3.0,
            65535.0,
            65536.0,
            70000.4,
            0.25 / 65535.0,
            1.0 / 512.0,
        ]);
        for kind in [
            ImageKind::Labels,
            ImageKind::Disparity,
            ImageKind::Unit,
            ImageKind::Field,
        ] {
            let want: Vec<u8> = values
                .iter()
                .flat_map(|&v| old16(v, kind).to_ne_bytes())
                .collect();
            assert_eq!(samples16(&values, kind), want, "{kind:?}");
        }
        for &v in &values {
            assert_eq!(to8(v), (v.clamp(0.0, 1.0) * 255.0).round() as u8, "{v:e}");
        }
    }

    #[test]
    fn png16_labels_and_disparity_conventions() {
        let img = Image::from_vec(3, 1, 1, vec![7.0, f32::NAN, 2.5]).unwrap();
        let labels = encode_bytes("labels", &img, Encoding::Png16, ImageKind::Labels).unwrap();
        let back = image::load_from_memory(&labels).unwrap().into_luma16();
        assert_eq!(back.into_raw(), vec![7, 0, 3]);
        let disp = encode_bytes("disparity", &img, Encoding::Png16, ImageKind::Disparity).unwrap();
        let back = image::load_from_memory(&disp).unwrap().into_luma16();
        assert_eq!(back.into_raw(), vec![7 * 256, 0, 640]);
    }
}
