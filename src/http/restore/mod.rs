//! `/v1/restore/*`: deconvolution, CG regularised restoration, denoising.

pub mod deconvolve;
pub mod denoise;
pub mod regularized;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::http::limits::{FieldLimit, Limited};
use crate::http::op::{OpEntry, entry};
use crate::kernels::Image;
use crate::kernels::restore::Psf;
use crate::kernels::restore::deconvolve::{MAX_PSF_SIDE, PSF_LENGTH, PSF_SIGMA};

/// The restoration family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<deconvolve::Deconvolve>(),
        entry::<regularized::RestoreRegularized>(),
        entry::<denoise::Denoise>(),
    ]
}

/// PSF shape.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum PsfKind {
    /// Isotropic Gaussian of `sigma` on a 2 ceil(3 sigma) + 1 square.
    Gaussian,
    /// Linear motion of `length` pixels at `angle` degrees (counter-clockwise from +x).
    Motion,
    /// Explicit `kernel` rows.
    Kernel,
}

/// A point-spread function: kernel rows `[[...], ...]` (API.md's form) or an object
/// `{"kind": "gaussian" | "motion" | "kernel", ...}`. Either way its centre is sample
/// (kw/2, kh/2), as for convolution kernels, and it is normalised to unit sum.
#[derive(Debug, Clone, ToSchema)]
#[serde(untagged)]
pub enum PsfSpec {
    /// Kernel rows (at most 257 x 257, finite, non-zero sum): the same as
    /// `{"kind": "kernel", "kernel": rows}`.
    Rows(Vec<Vec<f32>>),
    /// A PSF by kind.
    Object(PsfObject),
}

/// What a `psf` that is neither form gets told.
const PSF_FORMS: &str = "must be kernel rows [[...], ...] or an object {\"kind\": \"gaussian\" | \"motion\" | \"kernel\", ...}";

impl<'de> Deserialize<'de> for PsfSpec {
    /// The form is chosen by the JSON type (array or object) and read straight from the
    /// request, so an error inside the chosen form keeps its path (`psf.kind`, `psf[1]`)
    /// instead of serde's "did not match any variant".
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::value::{MapAccessDeserializer, SeqAccessDeserializer};
        struct Form;
        impl<'de> serde::de::Visitor<'de> for Form {
            type Value = PsfSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(PSF_FORMS)
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, a: A) -> Result<PsfSpec, A::Error> {
                Vec::<Vec<f32>>::deserialize(SeqAccessDeserializer::new(a)).map(PsfSpec::Rows)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, a: A) -> Result<PsfSpec, A::Error> {
                PsfObject::deserialize(MapAccessDeserializer::new(a)).map(PsfSpec::Object)
            }
        }
        d.deserialize_any(Form)
    }
}

/// A point-spread function by kind; its centre is sample (kw/2, kh/2) as for convolution
/// kernels, and it is normalised to unit sum.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PsfObject {
    /// Shape.
    pub kind: PsfKind,
    /// Gaussian standard deviation in pixels.
    #[serde(default)]
    pub sigma: Option<f32>,
    /// Motion length in pixels.
    #[serde(default)]
    pub length: Option<f32>,
    /// Motion direction in degrees (default 0).
    #[serde(default)]
    pub angle: Option<f32>,
    /// Kernel rows (finite, all of one length, non-zero sum).
    #[serde(default)]
    pub kernel: Option<Vec<Vec<f32>>>,
}

/// The PSF of kernel `rows`, validated under the name `field`.
fn kernel_psf(field: &str, rows: &[Vec<f32>]) -> Result<Psf, ApiError> {
    let (w, h) = PsfObject::KERNEL.check_matrix_at(field, rows)?;
    let data: Vec<f32> = rows.iter().flatten().copied().collect();
    if data.iter().map(|&v| f64::from(v)).sum::<f64>().abs() < 1e-12 {
        return Err(ApiError::invalid(field, "sums to zero"));
    }
    Ok(Psf::Kernel(Image::from_vec(w, h, 1, data)?))
}

impl PsfSpec {
    /// Validates and converts (fields named `psf`, `psf[i][j]` for rows, `psf.<name>` for the
    /// object).
    pub fn to_psf(&self) -> Result<Psf, ApiError> {
        match self {
            PsfSpec::Rows(rows) => kernel_psf("psf", rows),
            PsfSpec::Object(o) => o.to_psf(),
        }
    }
}

impl PsfObject {
    /// Validates and converts (fields named `psf.<name>`). Every given field is checked, also
    /// those this kind does not use.
    pub fn to_psf(&self) -> Result<Psf, ApiError> {
        if let Some(s) = self.sigma {
            Self::SIGMA.check_at("psf", s)?;
        }
        if let Some(l) = self.length {
            Self::LENGTH.check_at("psf", l)?;
        }
        if let Some(rows) = &self.kernel {
            Self::KERNEL.check_matrix_at("psf.kernel", rows)?;
        }
        Ok(match self.kind {
            PsfKind::Gaussian => {
                let s = self.sigma.ok_or_else(|| {
                    ApiError::invalid("psf.sigma", "is required for a gaussian PSF")
                })?;
                Psf::Gaussian { sigma: s }
            }
            PsfKind::Motion => {
                let l = self.length.ok_or_else(|| {
                    ApiError::invalid("psf.length", "is required for a motion PSF")
                })?;
                let a = self.angle.unwrap_or(0.0);
                if !a.is_finite() {
                    return Err(ApiError::invalid("psf.angle", "must be finite"));
                }
                Psf::Motion {
                    length: l,
                    angle: a,
                }
            }
            PsfKind::Kernel => {
                let rows = self.kernel.as_ref().ok_or_else(|| {
                    ApiError::invalid("psf.kernel", "is required for a kernel PSF")
                })?;
                kernel_psf("psf.kernel", rows)?
            }
        })
    }
}

impl PsfObject {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", PSF_SIGMA);
    const LENGTH: FieldLimit = FieldLimit::number("length", PSF_LENGTH);
    const KERNEL: FieldLimit = FieldLimit::matrix("kernel", MAX_PSF_SIDE);
}

impl Limited for PsfObject {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA, Self::LENGTH, Self::KERNEL];
}
