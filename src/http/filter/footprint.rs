//! The footprint (structuring element) fields shared by `/v1/filter/rank` and
//! `/v1/filter/morphology`.
//!
//! A request names its footprint in one of three ways:
//! - `footprint: {"shape": "square" | "cross" | "disk", "size": n}` (API.md's form);
//! - the flat top-level `shape` / `size` (the older form, kept as an alternative);
//! - `mask`: rows of 0/1, anchored at the centre cell `((w - 1) / 2, (h - 1) / 2)`.
//!
//! Giving more than one of them is a 422 naming the field that collides. With none, the footprint
//! is the 3 x 3 square.

use serde::Deserialize;
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::http::limits::{FieldLimit, Limited};
use crate::kernels::filter::footprint::{Footprint, FootprintShape, MAX_FOOTPRINT, SIZE};
use crate::kernels::range::Range;

/// Footprint shape by name, for an odd side `n` and offsets `(dx, dy)` from the centre:
/// `square` is the whole `n x n` square, `cross` its centre row and column, `disk` every offset
/// with `dx^2 + dy^2 <= ((n - 1) / 2)^2` (scikit-image `disk((n - 1) / 2)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FootprintShapeName {
    /// Every offset of the `n x n` square.
    Square,
    /// The centre row and column of the square: `dx = 0` or `dy = 0` (OpenCV `MORPH_CROSS`).
    Cross,
    /// Every offset with `dx^2 + dy^2 <= ((n - 1) / 2)^2` (scikit-image `disk((n - 1) / 2)`).
    Disk,
}

impl From<FootprintShapeName> for FootprintShape {
    fn from(s: FootprintShapeName) -> Self {
        match s {
            FootprintShapeName::Square => FootprintShape::Square,
            FootprintShapeName::Cross => FootprintShape::Cross,
            FootprintShapeName::Disk => FootprintShape::Disk,
        }
    }
}

/// A named footprint: `{"shape": "disk", "size": 7}`, centred on the output pixel.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"shape": "disk", "size": 7}))]
pub struct FootprintSpec {
    /// The shape.
    pub shape: FootprintShapeName,
    /// Odd side `n` of the enclosing square.
    pub size: usize,
}

fn check_size(field: &str, size: usize) -> Result<(), ApiError> {
    if size.is_multiple_of(2) || !SIZE.contains(size as f64) {
        return Err(ApiError::invalid(
            field,
            format!("must be an odd integer in {SIZE}, got {size}"),
        ));
    }
    Ok(())
}

/// The limits of the flat footprint fields a request (`rank`, `morphology`) carries: `size`
/// (odd as well, which JSON Schema cannot say) and `mask` (at most 255 x 255 cells of 0 or 1).
pub const FOOTPRINT_LIMITS: &[FieldLimit] = &[
    FieldLimit::number("size", SIZE),
    FieldLimit::grid("mask", MAX_FOOTPRINT, Range::int(0, 1)),
];

/// The footprint forms, of which a request gives at most one.
pub const FOOTPRINT_FORMS: &[&[&str]] = &[
    &["footprint", "shape", "mask"],
    &["footprint", "size", "mask"],
];

impl Limited for FootprintSpec {
    const LIMITS: &'static [FieldLimit] = &[FieldLimit::number("size", SIZE)];
}

/// The footprint of a request from its `footprint` object, flat `shape` / `size`, or `mask`
/// (at most one of the three forms; none gives the 3 x 3 square).
pub fn footprint(
    spec: Option<&FootprintSpec>,
    shape: Option<FootprintShapeName>,
    size: Option<usize>,
    mask: Option<&[Vec<u8>]>,
) -> Result<Footprint, ApiError> {
    // Each field's own range first, then the rule between the forms: an out-of-range `size`
    // is named as such even when it also collides with `footprint`.
    if let Some(n) = size {
        check_size("size", n)?;
    }
    if let Some(spec) = spec {
        check_size("footprint.size", spec.size)?;
        if shape.is_some() || size.is_some() {
            return Err(ApiError::invalid(
                "footprint",
                "give either footprint or the flat shape/size, not both",
            ));
        }
        if mask.is_some() {
            return Err(ApiError::invalid(
                "footprint",
                "give either footprint or mask, not both",
            ));
        }
        return Footprint::new(spec.shape.into(), spec.size)
            .map_err(|e| ApiError::invalid("footprint.size", e.to_string()));
    }
    if let Some(rows) = mask {
        if shape.is_some() || size.is_some() {
            return Err(ApiError::invalid(
                "mask",
                "give either mask or shape/size, not both",
            ));
        }
        let h = rows.len();
        let w = rows.first().map_or(0, Vec::len);
        if h == 0 || w == 0 || h > MAX_FOOTPRINT || w > MAX_FOOTPRINT {
            return Err(ApiError::invalid(
                "mask",
                format!("must be 1 to {MAX_FOOTPRINT} rows of 1 to {MAX_FOOTPRINT} columns"),
            ));
        }
        if rows.iter().any(|r| r.len() != w) {
            return Err(ApiError::invalid("mask", "rows must have equal lengths"));
        }
        if rows.iter().flatten().any(|&v| v > 1) {
            return Err(ApiError::invalid("mask", "cells must be 0 or 1"));
        }
        let cells = rows.iter().flatten().map(|&v| v == 1).collect();
        return Footprint::from_mask(w, h, cells, None)
            .map_err(|e| ApiError::invalid("mask", e.to_string()));
    }
    let size = size.unwrap_or(3);
    check_size("size", size)?;
    let shape = shape.unwrap_or(FootprintShapeName::Square);
    Footprint::new(shape.into(), size).map_err(|e| ApiError::invalid("size", e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(e: ApiError) -> String {
        e.errors[0].field.clone()
    }

    #[test]
    fn the_three_forms_and_their_collisions() {
        let disk = FootprintSpec {
            shape: FootprintShapeName::Disk,
            size: 5,
        };
        let from_object = footprint(Some(&disk), None, None, None).unwrap();
        let flat = footprint(None, Some(FootprintShapeName::Disk), Some(5), None).unwrap();
        assert_eq!(from_object, flat);
        assert_eq!(from_object, Footprint::disk(5).unwrap());
        assert_eq!(
            footprint(None, None, None, None).unwrap(),
            Footprint::square(3).unwrap()
        );
        // Out of range and colliding: the range is named first.
        assert_eq!(
            field(footprint(Some(&disk), None, Some(0), None).unwrap_err()),
            "size"
        );
        let both = footprint(Some(&disk), None, Some(5), None).unwrap_err();
        assert_eq!(
            (both.status.as_u16(), field(both)),
            (422, "footprint".into())
        );
        let with_mask = footprint(Some(&disk), None, None, Some(&[vec![1]])).unwrap_err();
        assert_eq!(field(with_mask), "footprint");
        let even = FootprintSpec { size: 4, ..disk };
        assert_eq!(
            field(footprint(Some(&even), None, None, None).unwrap_err()),
            "footprint.size"
        );
        assert_eq!(
            field(footprint(None, None, Some(0), None).unwrap_err()),
            "size"
        );
    }
}
