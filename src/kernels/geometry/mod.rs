//! Projective geometry: 2-D transforms and epipolar geometry fitted to point matches, robust
//! estimation, and the solvers they share.
//!
//! Conventions (the wire's): points are `[x, y]` pixels, `x` right, `y` down, `(0, 0)` the
//! centre of the top-left pixel; a 3x3 matrix `M` maps homogeneous `src` to `dst`
//! (`dst ~ M [x, y, 1]^T`, then divided by the third coordinate); a fundamental matrix `F`
//! satisfies `dst^T F src = 0`, an essential matrix `E` the same on `K^-1`-normalised points
//! (`F = K^-T E K^-1`). All maths is in `f64`.
//!
//! - [`normalize`]: Hartley normalisation and point mapping;
//! - [`transform`]: translation, euclidean, similarity, affine (closed form / least squares) and
//!   homography (normalised DLT, then Levenberg-Marquardt on the transfer error);
//! - [`epipolar`]: fundamental (normalised eight-point, rank 2) and essential (given `K`,
//!   singular values `(s, s, 0)`) matrices, Sampson and epipolar distances;
//! - [`robust`]: the one entry point [`fit`]: plain least squares, RANSAC, MSAC or LMedS with an
//!   adaptive iteration count, a seeded generator and a final refit on the inliers;
//! - [`image_match`]: two images registered by features, matching and a robust fit;
//!   [`refine`]: sub-pixel re-measurement of homography matches by patch alignment;
//! - [`stitch`]: panoramas: pairwise registration, chained homographies, feather blending;
//! - [`vanishing`]: vanishing points of line families and the focal length of two orthogonal
//!   ones; [`triangulate`]: 3-D points from two cameras (linear DLT, midpoint);
//! - [`lm`]: a general Levenberg-Marquardt solver (residual closure, numeric or analytic
//!   Jacobian); [`rng`]: the seeded generator.
//!
//! Degenerate input (too few points, lists of different lengths, non-finite, coincident or
//! collinear points, no consensus) is a [`FitError`], never a NaN matrix.

// `!(a > b)` is how these modules refuse NaN along with the small values: on purpose.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod epipolar;
pub mod image_match;
pub mod lm;
pub mod normalize;
pub mod refine;
pub mod rng;
pub mod robust;
pub mod stitch;
pub mod transform;
pub mod triangulate;
pub mod vanishing;

pub use robust::{FitParams, FitResult, Robust, fit, residuals};

use crate::kernels::KernelError;

/// A point `[x, y]` in pixels.
pub type Point = [f64; 2];

/// A model fitted to point matches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    /// `dst = src + t` (2 dof, 1 point).
    Translation,
    /// Rotation and translation (3 dof, 2 points).
    Euclidean,
    /// Rotation, uniform scale and translation (4 dof, 2 points).
    Similarity,
    /// Linear map and translation (6 dof, 3 non-collinear points).
    Affine,
    /// Projective map (8 dof, 4 points, no three collinear).
    Homography,
    /// Fundamental matrix, `dst^T F src = 0` (7 dof; 8 points for the eight-point algorithm).
    Fundamental,
    /// Essential matrix for a known `K` (5 dof; 8 points for the eight-point algorithm).
    Essential,
}

impl Model {
    /// Fewest matches that determine the model (the size of a RANSAC sample).
    pub fn min_points(self) -> usize {
        match self {
            Model::Translation => 1,
            Model::Euclidean | Model::Similarity => 2,
            Model::Affine => 3,
            Model::Homography => 4,
            Model::Fundamental | Model::Essential => 8,
        }
    }

    /// Whether the model is a point transfer `dst ~ M src` (not an epipolar constraint).
    pub fn is_transfer(self) -> bool {
        !matches!(self, Model::Fundamental | Model::Essential)
    }

    /// The model's name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            Model::Translation => "translation",
            Model::Euclidean => "euclidean",
            Model::Similarity => "similarity",
            Model::Affine => "affine",
            Model::Homography => "homography",
            Model::Fundamental => "fundamental",
            Model::Essential => "essential",
        }
    }
}

/// Why a model could not be fitted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer matches than the model needs.
    #[error("src: {model} needs at least {need} point pairs, got {got}")]
    TooFew {
        /// The model's name.
        model: &'static str,
        /// Its minimum.
        need: usize,
        /// Matches given.
        got: usize,
    },
    /// `src` and `dst` hold different numbers of points.
    #[error("dst: must hold as many points as src ({src}), got {dst}")]
    LengthMismatch {
        /// Points in `src`.
        src: usize,
        /// Points in `dst`.
        dst: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{field}[{index}]: coordinates must be finite")]
    NonFinite {
        /// `src` or `dst`.
        field: &'static str,
        /// The point's index.
        index: usize,
    },
    /// The points do not determine the model (coincident, collinear, planar for `F`).
    #[error("{field}: degenerate configuration: {reason}")]
    Degenerate {
        /// The list at fault (`src`, `dst`, `K`).
        field: &'static str,
        /// What is degenerate.
        reason: String,
    },
    /// The robust search found no model supported by enough matches.
    #[error(
        "src: no consensus: the best model has {inliers} inliers within the threshold, fewer than the {needed} required (raise threshold or lower min_inliers)"
    )]
    NoConsensus {
        /// Inliers of the best model.
        inliers: usize,
        /// Inliers required.
        needed: usize,
    },
    /// The job's stop flag was raised during the search.
    #[error("cancelled")]
    Cancelled,
}

impl FitError {
    /// The request field the error is about.
    pub fn field(&self) -> String {
        match self {
            FitError::TooFew { .. } | FitError::NoConsensus { .. } | FitError::Cancelled => {
                "src".into()
            }
            FitError::LengthMismatch { .. } => "dst".into(),
            FitError::NonFinite { field, index } => format!("{field}[{index}]"),
            FitError::Degenerate { field, .. } => (*field).into(),
        }
    }
}

impl FitError {
    /// The kernel error of this fit error: [`KernelError::Invalid`] naming [`FitError::field`]
    /// (a named conversion: a second `From` into `KernelError` would make `?` ambiguous in
    /// closures elsewhere).
    pub fn into_kernel(self) -> KernelError {
        if self == FitError::Cancelled {
            return KernelError::Cancelled;
        }
        let field = self.field();
        let full = self.to_string();
        let message = full
            .strip_prefix(&format!("{field}: "))
            .unwrap_or(&full)
            .to_string();
        KernelError::invalid(field, message)
    }
}

/// Checks the shape of a match list: equal lengths, at least `model.min_points()`, finite.
pub fn check_matches(src: &[Point], dst: &[Point], model: Model) -> Result<(), FitError> {
    if src.len() != dst.len() {
        return Err(FitError::LengthMismatch {
            src: src.len(),
            dst: dst.len(),
        });
    }
    if src.len() < model.min_points() {
        return Err(FitError::TooFew {
            model: model.name(),
            need: model.min_points(),
            got: src.len(),
        });
    }
    for (field, pts) in [("src", src), ("dst", dst)] {
        if let Some(index) = pts
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(FitError::NonFinite { field, index });
        }
    }
    Ok(())
}
