//! Parameter ranges: the one definition of each limit a kernel's parameter must respect.
//!
//! A kernel exports the [`Range`] of each bounded parameter beside its `*Params` (for example
//! [`crate::kernels::filter::gaussian::SIGMA`]) and checks its input with it; the HTTP layer
//! checks request fields with the same constant and the OpenAPI document states it as JSON
//! Schema keywords (`minimum`, `exclusiveMinimum`, `maximum`), so the three cannot drift.

use std::borrow::Cow;
use std::fmt;

use crate::kernels::KernelError;

/// A numeric interval: `[min, max]`, with either end open when its flag says so.
///
/// `integer` ranges hold whole numbers only (counts, sizes, iterations); their bounds are
/// printed without a fractional part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
    /// `min` itself is excluded.
    pub min_open: bool,
    /// `max` itself is excluded.
    pub max_open: bool,
    /// Whole numbers only.
    pub integer: bool,
}

impl Range {
    /// `[min, max]` on real numbers.
    pub const fn closed(min: f64, max: f64) -> Self {
        Self {
            min,
            max,
            min_open: false,
            max_open: false,
            integer: false,
        }
    }

    /// `(0, max]` on real numbers: a strictly positive scale such as a standard deviation.
    pub const fn positive(max: f64) -> Self {
        Self {
            min: 0.0,
            max,
            min_open: true,
            max_open: false,
            integer: false,
        }
    }

    /// `(min, max]` on real numbers.
    pub const fn above(min: f64, max: f64) -> Self {
        Self {
            min,
            max,
            min_open: true,
            max_open: false,
            integer: false,
        }
    }

    /// `[min, max]` on whole numbers.
    pub const fn int(min: i64, max: i64) -> Self {
        Self {
            min: min as f64,
            max: max as f64,
            min_open: false,
            max_open: false,
            integer: true,
        }
    }

    /// Whether `v` lies inside (NaN never does).
    pub fn contains(&self, v: f64) -> bool {
        let lo = if self.min_open {
            v > self.min
        } else {
            v >= self.min
        };
        let hi = if self.max_open {
            v < self.max
        } else {
            v <= self.max
        };
        lo && hi
    }

    /// `v` if it lies inside, else an [`KernelError::Invalid`] naming `field`, the range and
    /// the value.
    pub fn check<T: Bounded>(
        &self,
        field: impl Into<Cow<'static, str>>,
        v: T,
    ) -> Result<T, KernelError> {
        // Compared at the value's precision: an `f32` field holds the `f32` nearest to the
        // decimal a client sent (0.01 becomes 0.0099999998), which must not fall outside a
        // range that states 0.01 as its end.
        let at = Range {
            min: T::at_precision(self.min),
            max: T::at_precision(self.max),
            ..*self
        };
        if at.contains(v.as_f64()) {
            Ok(v)
        } else {
            Err(KernelError::invalid(
                field,
                format!("must be in {self}, got {v}"),
            ))
        }
    }
}

fn bound(v: f64, integer: bool, f: &mut fmt::Formatter<'_>) -> fmt::Result {
    if integer || (v.fract() == 0.0 && v.abs() < 1e15) {
        write!(f, "{}", v as i64)
    } else {
        write!(f, "{v}")
    }
}

impl fmt::Display for Range {
    /// Interval notation: `(0, 1000]`, `[1, 255]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if self.min_open { "(" } else { "[" })?;
        bound(self.min, self.integer, f)?;
        f.write_str(", ")?;
        bound(self.max, self.integer, f)?;
        f.write_str(if self.max_open { ")" } else { "]" })
    }
}

/// A number a [`Range`] can check.
pub trait Bounded: Copy + fmt::Display {
    /// The value as `f64` (exact for every value a parameter takes).
    fn as_f64(self) -> f64;
    /// A range's end `b` as this type holds it (the nearest value of the type).
    fn at_precision(b: f64) -> f64 {
        b
    }
}

macro_rules! bounded {
    ($($t:ty),*) => {$(
        impl Bounded for $t {
            fn as_f64(self) -> f64 {
                self as f64
            }
        }
    )*};
}
bounded!(f64, usize, u32, u64, i32, i64);

impl Bounded for f32 {
    fn as_f64(self) -> f64 {
        f64::from(self)
    }
    fn at_precision(b: f64) -> f64 {
        f64::from(b as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_open_and_closed() {
        let r = Range::positive(100.0);
        assert!(!r.contains(0.0));
        assert!(r.contains(1e-9));
        assert!(r.contains(100.0));
        assert!(!r.contains(100.0001));
        assert!(!r.contains(f64::NAN));
        let i = Range::int(1, 255);
        assert!(i.contains(1.0) && i.contains(255.0) && !i.contains(0.0) && !i.contains(256.0));
    }

    #[test]
    fn errors_name_field_range_and_value() {
        let e = Range::positive(1000.0)
            .check("sigma_y", 0.0f32)
            .unwrap_err();
        assert_eq!(e.to_string(), "sigma_y: must be in (0, 1000], got 0");
        let e = Range::int(1, 255).check("size", 300usize).unwrap_err();
        assert_eq!(e.to_string(), "size: must be in [1, 255], got 300");
        assert_eq!(Range::closed(-0.5, 2.5).to_string(), "[-0.5, 2.5]");
        assert_eq!(Range::int(3, 9).check("k", 5usize), Ok(5));
    }

    #[test]
    fn f32_values_meet_their_decimal_ends() {
        // 0.01f32 < 0.01f64 and 0.1f32 > 0.1f64: each end is the f32 a client's "0.01" becomes.
        let r = Range::closed(0.01, 0.1);
        assert_eq!(r.check("gamma", 0.01f32), Ok(0.01));
        assert_eq!(r.check("gamma", 0.1f32), Ok(0.1));
        assert!(r.check("gamma", 0.0099f32).is_err());
        assert!(r.check("gamma", 0.01f64 - 1e-12).is_err());
    }
}
