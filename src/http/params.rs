//! Wire types shared by several families (paddings, ...), and their mapping to kernel types.

use serde::Deserialize;
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::kernels::Padding;

/// Border handling by name (see `kernels::border` for the table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum PaddingName {
    /// Zeros outside.
    Zero,
    /// `value` outside.
    Constant,
    /// The nearest edge sample (OpenCV BORDER_REPLICATE).
    Replicate,
    /// Periodic wrap (SciPy `wrap`).
    Circular,
    /// Mirror without repeating the edge (OpenCV BORDER_REFLECT_101).
    Reflect,
    /// Mirror repeating the edge (SciPy `symm`).
    Symmetric,
}

/// The kernel padding for `padding` (defaulting to `default`) and the optional constant `value`.
pub fn padding(
    name: Option<PaddingName>,
    value: Option<f32>,
    default: PaddingName,
) -> Result<Padding, ApiError> {
    let name = name.unwrap_or(default);
    if let Some(v) = value {
        if name != PaddingName::Constant {
            return Err(ApiError::invalid(
                "value",
                "applies only with padding \"constant\"",
            ));
        }
        if !v.is_finite() {
            return Err(ApiError::invalid(
                "value",
                format!("must be finite, got {v}"),
            ));
        }
    }
    Ok(match name {
        PaddingName::Zero => Padding::Zero,
        PaddingName::Constant => Padding::Constant(value.unwrap_or(0.0)),
        PaddingName::Replicate => Padding::Replicate,
        PaddingName::Circular => Padding::Circular,
        PaddingName::Reflect => Padding::Reflect,
        PaddingName::Symmetric => Padding::Symmetric,
    })
}

/// `v` must lie in `(0, max]` (NaN refused); returns it.
pub fn check_positive(field: &str, v: f32, max: f32) -> Result<f32, ApiError> {
    if !(v > 0.0 && v <= max) {
        return Err(ApiError::invalid(
            field,
            format!("must be in (0, {max}], got {v}"),
        ));
    }
    Ok(v)
}

/// Checks that a list-of-rows matrix is rectangular, non-empty, at most `max` x `max` and finite.
pub fn check_matrix(
    field: &str,
    rows: &[Vec<f32>],
    max: usize,
) -> Result<(usize, usize), ApiError> {
    let h = rows.len();
    let w = rows.first().map_or(0, Vec::len);
    if h == 0 || w == 0 {
        return Err(ApiError::invalid(
            field,
            "must be a non-empty list of non-empty rows",
        ));
    }
    if h > max || w > max {
        return Err(ApiError::invalid(
            field,
            format!("must be at most {max} x {max}, got {w} x {h} (columns x rows)"),
        ));
    }
    for (i, r) in rows.iter().enumerate() {
        if r.len() != w {
            return Err(ApiError::invalid(
                &format!("{field}[{i}]"),
                format!("has {} entries; row 0 has {w}", r.len()),
            ));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(ApiError::invalid(
                &format!("{field}[{i}][{j}]"),
                "must be finite",
            ));
        }
    }
    Ok((w, h))
}
