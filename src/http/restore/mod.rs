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

/// A point-spread function; its centre is sample (kw/2, kh/2) as for convolution kernels, and it
/// is normalised to unit sum.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PsfSpec {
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

impl PsfSpec {
    /// Validates and converts (fields named `psf.<name>`). Every given field is checked, also
    /// those this kind does not use.
    pub fn to_psf(&self) -> Result<Psf, ApiError> {
        if let Some(s) = self.sigma {
            Self::SIGMA.check_at("psf", s)?;
        }
        if let Some(l) = self.length {
            Self::LENGTH.check_at("psf", l)?;
        }
        let kernel = match &self.kernel {
            Some(rows) => Some(Self::KERNEL.check_matrix_at("psf.kernel", rows)?),
            None => None,
        };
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
                let (Some(rows), Some((w, h))) = (&self.kernel, kernel) else {
                    return Err(ApiError::invalid(
                        "psf.kernel",
                        "is required for a kernel PSF",
                    ));
                };
                let data: Vec<f32> = rows.iter().flatten().copied().collect();
                if data.iter().map(|&v| f64::from(v)).sum::<f64>().abs() < 1e-12 {
                    return Err(ApiError::invalid("psf.kernel", "sums to zero"));
                }
                Psf::Kernel(Image::from_vec(w, h, 1, data)?)
            }
        })
    }
}

impl PsfSpec {
    const SIGMA: FieldLimit = FieldLimit::number("sigma", PSF_SIGMA);
    const LENGTH: FieldLimit = FieldLimit::number("length", PSF_LENGTH);
    const KERNEL: FieldLimit = FieldLimit::matrix("kernel", MAX_PSF_SIDE);
}

impl Limited for PsfSpec {
    const LIMITS: &'static [FieldLimit] = &[Self::SIGMA, Self::LENGTH, Self::KERNEL];
}
