//! Cost admission: a job's peak memory is estimated from its inputs and parameters before it
//! runs ([`crate::http::op::Operation::peak_bytes`]).
//!
//! The inputs are known before any pixel is decoded: the body's image objects are found in the
//! parsed JSON (any object with a `data` or `raw` string), and each one's width, height and
//! channels are read from the file header (PNG IHDR, JPEG SOF, PNM/PFM header, `.flo` header;
//! `raw` states them), from a short base64 prefix. An image whose header cannot be read counts
//! nothing: its decoding fails before any kernel runs. An image over the pixel limit also counts
//! nothing: the decoder refuses it (413) from the same header.
//!
//! A job whose estimate exceeds `--max-job-bytes` is refused (422, naming the limit and the
//! estimate); the others share the `--max-memory` budget of the pool
//! ([`crate::jobs::MemoryBudget`]).

use base64::Engine as _;

use crate::http::codec::B64;

/// Bytes of one `f32` sample.
pub const F32: u64 = 4;

/// The default estimate's factor: f32 copies of the input's samples a plain filter holds at its
/// peak (the decoded input, its f32 conversion, one or two intermediate planes, the output and
/// its encoded file), rounded up.
pub const DEFAULT_FACTOR: u64 = 8;

/// Width, height and samples per pixel of one input image, as its header states them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ImageDims {
    /// Columns.
    pub width: u64,
    /// Rows.
    pub height: u64,
    /// Samples per pixel after decoding (alpha dropped).
    pub channels: u64,
}

impl ImageDims {
    /// `width * height`.
    pub fn pixels(&self) -> u64 {
        self.width.saturating_mul(self.height)
    }
    /// `width * height * channels`.
    pub fn samples(&self) -> u64 {
        self.pixels().saturating_mul(self.channels.max(1))
    }
}

/// The input images of a request, by JSON path (`image`, `left`, `images[2]`).
#[derive(Debug, Clone)]
pub struct Inputs {
    images: Vec<(String, ImageDims)>,
    max_pixels: u64,
}

impl Default for Inputs {
    fn default() -> Self {
        Self::new(Vec::new())
    }
}

impl Inputs {
    /// Inputs from a list (tests, kernels' own checks).
    pub fn new(images: Vec<(String, ImageDims)>) -> Self {
        Self {
            images,
            max_pixels: u64::MAX,
        }
    }
    /// The service's pixel limit: an estimate of an output image can clamp its size to it
    /// (a larger one is refused by the operation, naming its field).
    pub fn max_pixels(&self) -> u64 {
        self.max_pixels
    }
    /// Adds the images of `other` (a binary body's file beside the query's fields).
    pub fn extend(&mut self, other: Inputs) {
        self.images.extend(other.images);
    }
    /// Every input image found, in body order.
    pub fn images(&self) -> &[(String, ImageDims)] {
        &self.images
    }
    /// The image at JSON path `field`, if the body has one whose header was read.
    pub fn get(&self, field: &str) -> Option<ImageDims> {
        self.images
            .iter()
            .find(|(f, _)| f == field)
            .map(|(_, d)| *d)
    }
    /// The image with the most samples (zero when there is none).
    pub fn largest(&self) -> ImageDims {
        self.images
            .iter()
            .map(|(_, d)| *d)
            .max_by_key(|d| d.samples())
            .unwrap_or_default()
    }
    /// Samples of every input together.
    pub fn total_samples(&self) -> u64 {
        self.images
            .iter()
            .fold(0u64, |a, (_, d)| a.saturating_add(d.samples()))
    }
    /// The conservative estimate every operation gets unless it states its own:
    /// [`DEFAULT_FACTOR`] f32 copies of all its input samples.
    pub fn default_peak_bytes(&self) -> u64 {
        self.total_samples()
            .saturating_mul(F32)
            .saturating_mul(DEFAULT_FACTOR)
    }

    /// Finds the image objects of a parsed body and reads their headers; images over
    /// `max_pixels` are left out (the decoder refuses them).
    pub fn from_body(body: &serde_json::Value, max_pixels: u64) -> Self {
        let mut images = Vec::new();
        walk(body, String::new(), 0, &mut images);
        images.retain(|(_, d)| d.pixels() <= max_pixels);
        Self { images, max_pixels }
    }

    /// The inputs of a body whose only image is the file `bytes` at field `field`.
    pub fn from_file(field: &str, bytes: &[u8], max_pixels: u64) -> Self {
        let images = file_dims(bytes)
            .filter(|d| d.pixels() <= max_pixels)
            .map(|d| vec![(field.to_string(), d)])
            .unwrap_or_default();
        Self { images, max_pixels }
    }
}

fn walk(v: &serde_json::Value, path: String, depth: usize, out: &mut Vec<(String, ImageDims)>) {
    if depth > 16 || out.len() > 4096 {
        return;
    }
    match v {
        serde_json::Value::Object(map) => {
            if let Some(serde_json::Value::String(data)) = map.get("data") {
                if let Some(d) = base64_file_dims(data) {
                    out.push((path, d));
                }
                return;
            }
            if let Some(serde_json::Value::String(_)) = map.get("raw") {
                let n = |k: &str| map.get(k).and_then(serde_json::Value::as_u64);
                if let (Some(width), Some(height), Some(channels)) =
                    (n("width"), n("height"), n("channels"))
                {
                    out.push((
                        path,
                        ImageDims {
                            width,
                            height,
                            channels: channels.min(4),
                        },
                    ));
                }
                return;
            }
            for (k, v) in map {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                walk(v, p, depth + 1, out);
            }
        }
        serde_json::Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                walk(v, format!("{path}[{i}]"), depth + 1, out);
            }
        }
        _ => {}
    }
}

/// Base64 characters decoded to find a header (48 KiB of file); a JPEG whose frame header comes
/// later (large metadata) is decoded whole.
const PREFIX_CHARS: usize = 64 << 10;

fn base64_file_dims(data: &str) -> Option<ImageDims> {
    let cut = data.len().min(PREFIX_CHARS) / 4 * 4;
    let prefix = B64.decode(&data.as_bytes()[..cut]).ok()?;
    match file_dims(&prefix) {
        Some(d) => Some(d),
        None if cut < data.len() && prefix.starts_with(&[0xFF, 0xD8]) => {
            file_dims(&B64.decode(data.as_bytes()).ok()?)
        }
        None => None,
    }
}

/// The dimensions a file's header declares (PNG, JPEG, PNM, PFM, `.flo`), from its first bytes.
pub fn file_dims(b: &[u8]) -> Option<ImageDims> {
    let dims = |w: u64, h: u64, c: u64| {
        Some(ImageDims {
            width: w,
            height: h,
            channels: c,
        })
    };
    if b.len() >= 26 && b.starts_with(b"\x89PNG\r\n\x1a\n") && &b[12..16] == b"IHDR" {
        let w = u32::from_be_bytes([b[16], b[17], b[18], b[19]]);
        let h = u32::from_be_bytes([b[20], b[21], b[22], b[23]]);
        // Colour types 0 (gray) and 4 (gray + alpha) decode to 1 channel, the others to 3.
        let c = if matches!(b[25], 0 | 4) { 1 } else { 3 };
        return dims(w.into(), h.into(), c);
    }
    if b.starts_with(&[0xFF, 0xD8]) {
        return jpeg_dims(b);
    }
    if b.len() >= 12 && b.starts_with(b"PIEH") {
        let w = i32::from_le_bytes([b[4], b[5], b[6], b[7]]).max(0) as u64;
        let h = i32::from_le_bytes([b[8], b[9], b[10], b[11]]).max(0) as u64;
        return dims(w, h, 2);
    }
    if b.len() >= 2 && b[0] == b'P' {
        let c = match b[1] {
            b'f' | b'1' | b'2' | b'4' | b'5' => 1,
            b'F' | b'3' | b'6' => 3,
            _ => return None,
        };
        let mut tokens = header_tokens(&b[2..]);
        let w = tokens.next()?.parse().ok()?;
        let h = tokens.next()?.parse().ok()?;
        return dims(w, h, c);
    }
    None
}

/// Whitespace-separated tokens of a PNM/PFM header, `#` comments skipped. A comment ends at
/// the next line feed or carriage return, as Netpbm (and the decoder) read it; a token is read
/// whole, however long (`000...032` is 32 to the decoder too).
fn header_tokens(b: &[u8]) -> impl Iterator<Item = &str> {
    let mut pos = 0;
    std::iter::from_fn(move || {
        loop {
            while pos < b.len() && b[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos < b.len() && b[pos] == b'#' {
                while pos < b.len() && !matches!(b[pos], b'\n' | b'\r') {
                    pos += 1;
                }
                continue;
            }
            break;
        }
        let start = pos;
        while pos < b.len() && !b[pos].is_ascii_whitespace() {
            pos += 1;
        }
        (pos > start)
            .then(|| std::str::from_utf8(&b[start..pos]).ok())
            .flatten()
    })
}

/// The frame header (SOFn) of a JPEG: `FF Cn, length, precision, height, width, components`.
fn jpeg_dims(b: &[u8]) -> Option<ImageDims> {
    let mut i = 2;
    while i + 4 <= b.len() {
        if b[i] != 0xFF {
            return None;
        }
        let marker = b[i + 1];
        if marker == 0xFF {
            i += 1;
            continue;
        }
        if matches!(marker, 0xD0..=0xD9 | 0x01) {
            i += 2;
            continue;
        }
        let len = u16::from_be_bytes([b[i + 2], b[i + 3]]) as usize;
        let is_sof = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_sof {
            let s = b.get(i + 4..i + 10)?;
            let h = u16::from_be_bytes([s[1], s[2]]);
            let w = u16::from_be_bytes([s[3], s[4]]);
            let c = if s[5] == 1 { 1 } else { 3 };
            return Some(ImageDims {
                width: w.into(),
                height: h.into(),
                channels: c,
            });
        }
        if marker == 0xDA {
            return None;
        }
        i += 2 + len;
    }
    None
}

/// The memory of a job's inputs and answer: the decoded inputs as f32 and `out_samples` output
/// samples as f32 plus their encoded copy (base64 `raw` is 4/3 of them; PNGs are smaller).
pub fn io_bytes(inputs: &Inputs, out_samples: u64) -> u64 {
    inputs
        .total_samples()
        .saturating_mul(F32)
        .saturating_add(out_samples.saturating_mul(F32 * 3))
}

/// `(width, height, channels)` as `usize` for a kernel's estimate.
pub fn usize3(d: ImageDims) -> (usize, usize, usize) {
    let u = |v: u64| usize::try_from(v).unwrap_or(usize::MAX);
    (u(d.width), u(d.height), u(d.channels))
}

/// `n` bytes written for a reader: `123 B`, `4.5 MiB`, `1.25 GiB`.
pub fn human_bytes(n: u64) -> String {
    const MIB: f64 = (1u64 << 20) as f64;
    let f = n as f64;
    if n >= 1 << 30 {
        format!("{:.2} GiB", f / (MIB * 1024.0))
    } else if n >= 1 << 20 {
        format!("{:.1} MiB", f / MIB)
    } else {
        format!("{n} B")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::http::codec::{Encoding, ImageKind, encode_bytes};
    use crate::kernels::Image;

    #[test]
    fn headers_give_the_encoded_dimensions() {
        let img = Image::zeros(7, 5, 3);
        let gray = Image::zeros(7, 5, 1);
        for (im, enc, c) in [
            (&img, Encoding::Png, 3),
            (&gray, Encoding::Png16, 1),
            (&img, Encoding::Pfm, 3),
            (&gray, Encoding::Pfm, 1),
        ] {
            let bytes = encode_bytes("x", im, enc, ImageKind::Unit).unwrap();
            assert_eq!(
                file_dims(&bytes),
                Some(ImageDims {
                    width: 7,
                    height: 5,
                    channels: c
                })
            );
        }
        let mut jpeg = Vec::new();
        image::RgbImage::new(9, 4)
            .write_to(
                &mut std::io::Cursor::new(&mut jpeg),
                image::ImageFormat::Jpeg,
            )
            .unwrap();
        assert_eq!(file_dims(&jpeg).map(|d| (d.width, d.height)), Some((9, 4)));
        assert_eq!(
            file_dims(b"P5\n# c\n12 3\n255\n").map(|d| (d.width, d.height, d.channels)),
            Some((12, 3, 1))
        );
    }

    /// Found by `fuzz/run.sh decode_pnm`: a comment ended by a carriage return. The sniffer
    /// read on past it to `255 x 0` while the decoder made a 1 x 2 image, so admission would
    /// have under-estimated the job.
    #[test]
    fn pnm_comments_end_at_a_carriage_return_as_the_decoder_reads_them() {
        let file = b"P2\n# com\n# comm128 25\r1 2 2\n255\n0 125\n1 2 3\n";
        let d = file_dims(file).map(|d| (d.width, d.height));
        assert_eq!(d, Some((1, 2)));
        let img = crate::http::codec::decode_file_any(
            "image",
            file,
            crate::http::codec::DecodeLimits {
                max_pixels: 1 << 20,
            },
        )
        .unwrap();
        assert_eq!((img.width(), img.height()), (1, 2));
    }

    /// Found by `fuzz/run.sh decode_pnm`: a width of 70 digits with leading zeros. The sniffer
    /// cut tokens at 64 bytes and read `0 x 32`; the decoder made 32 x 1.
    #[test]
    fn pnm_tokens_are_read_whole() {
        let mut file = b"P5 ".to_vec();
        file.extend(std::iter::repeat_n(b'0', 68));
        file.extend(b"32 1\n255\n");
        file.extend([7u8; 32]);
        let d = file_dims(&file).map(|d| (d.width, d.height));
        assert_eq!(d, Some((32, 1)));
        let img = crate::http::codec::decode_file_any(
            "image",
            &file,
            crate::http::codec::DecodeLimits {
                max_pixels: 1 << 20,
            },
        )
        .unwrap();
        assert_eq!((img.width(), img.height()), (32, 1));
    }

    #[test]
    fn body_images_are_found_by_path() {
        let png =
            encode_bytes("x", &Image::zeros(4, 3, 1), Encoding::Png, ImageKind::Unit).unwrap();
        let data = B64.encode(&png);
        let body = serde_json::json!({
            "left": {"data": data},
            "images": [{"raw": "AAAA", "width": 10, "height": 2, "channels": 2}],
            "bomb": {"raw": "", "width": 100000, "height": 100000, "channels": 1},
            "sigma": 3
        });
        let inputs = Inputs::from_body(&body, 1 << 20);
        assert_eq!(inputs.get("left").map(|d| d.pixels()), Some(12));
        assert_eq!(inputs.get("images[0]").map(|d| d.samples()), Some(40));
        assert_eq!(inputs.get("bomb"), None);
        assert_eq!(
            inputs.default_peak_bytes(),
            (12 + 40) * F32 * DEFAULT_FACTOR
        );
    }
}
