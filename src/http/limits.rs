//! Field limits: each request field's range or length, declared once and used twice.
//!
//! A route declares a [`FieldLimit`] per bounded field, built from the kernel's own
//! [`Range`] constant (or a length), checks the field with it in `run`, and lists it in the
//! [`Limited`] impl of its wire type; the OpenAPI generator writes the same limits into the
//! document as JSON Schema keywords (`minimum` / `exclusiveMinimum` / `maximum`, `minItems` /
//! `maxItems`). The check, the kernel and the document read one constant, so they cannot drift.

use std::borrow::Cow;

use serde_json::{Map, Value, json};
use utoipa::ToSchema;

use crate::http::error::ApiError;
use crate::http::params::check_matrix;
use crate::kernels::range::{Bounded, Range};

/// What a field must satisfy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// A number in a range.
    Number(Range),
    /// A list of `min..=max` items.
    Items {
        /// Fewest items.
        min: usize,
        /// Most items.
        max: usize,
    },
    /// A matrix as a list of rows: 1 to `max` rows of 1 to `max` finite numbers, all rows of
    /// one length (the last two are checked, not expressible in JSON Schema).
    Matrix {
        /// Most rows and most columns.
        max: usize,
    },
    /// A grid as a list of rows: 1 to `max` rows of 1 to `max` whole numbers in `cells` (a 0/1
    /// mask); equal row lengths are checked, not expressible in JSON Schema.
    Grid {
        /// Most rows and most columns.
        max: usize,
        /// The range of every cell.
        cells: Range,
    },
    /// One of a few whole numbers (`paths`: 4 or 8).
    Values(&'static [i64]),
    /// A list of `min..=max` numbers, each in a range (a fixed-length vector such as an
    /// `[r, g, b]` target is `min == max`).
    Each {
        /// The range of every item.
        range: Range,
        /// Fewest items.
        min: usize,
        /// Most items.
        max: usize,
    },
}

/// One request field and its rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldLimit {
    /// The field's name in its object.
    pub field: &'static str,
    /// What it must satisfy.
    pub rule: Rule,
}

impl FieldLimit {
    /// A number in `range`.
    pub const fn number(field: &'static str, range: Range) -> Self {
        Self {
            field,
            rule: Rule::Number(range),
        }
    }

    /// A list of `min..=max` items.
    pub const fn items(field: &'static str, min: usize, max: usize) -> Self {
        Self {
            field,
            rule: Rule::Items { min, max },
        }
    }

    /// A matrix of at most `max` x `max`.
    pub const fn matrix(field: &'static str, max: usize) -> Self {
        Self {
            field,
            rule: Rule::Matrix { max },
        }
    }

    /// A grid of at most `max` x `max` whole numbers, each in `cells`.
    pub const fn grid(field: &'static str, max: usize, cells: Range) -> Self {
        Self {
            field,
            rule: Rule::Grid { max, cells },
        }
    }

    /// One of `values`.
    pub const fn values(field: &'static str, values: &'static [i64]) -> Self {
        Self {
            field,
            rule: Rule::Values(values),
        }
    }

    /// `v` if it is one of a [`Rule::Values`] limit's values; else a 422 naming them.
    pub fn check_value<T: Bounded>(&self, v: T) -> Result<T, ApiError> {
        let Rule::Values(values) = self.rule else {
            panic!("{} is not a values limit", self.field)
        };
        if values.iter().any(|&x| x as f64 == v.as_f64()) {
            return Ok(v);
        }
        let list: Vec<String> = values.iter().map(|x| x.to_string()).collect();
        Err(ApiError::invalid(
            self.field,
            format!("must be one of {}, got {v}", list.join(", ")),
        ))
    }

    /// A list of `min..=max` numbers, each in `range`.
    pub const fn each(field: &'static str, range: Range, min: usize, max: usize) -> Self {
        Self {
            field,
            rule: Rule::Each { range, min, max },
        }
    }

    /// The range of a [`Rule::Number`] limit.
    pub fn range(&self) -> Range {
        match self.rule {
            Rule::Number(r) => r,
            _ => panic!("{} is not a number limit", self.field),
        }
    }

    /// `v` if it lies in the field's range; else a 422 naming the field, range and value.
    pub fn check<T: Bounded>(&self, v: T) -> Result<T, ApiError> {
        Ok(self.range().check(self.field, v)?)
    }

    /// [`FieldLimit::check`] for an optional field: `v` unchanged when absent or in range. Every
    /// given field is checked, also where the request's other fields make it unused.
    pub fn check_opt<T: Bounded>(&self, v: Option<T>) -> Result<Option<T>, ApiError> {
        v.map(|v| self.check(v)).transpose()
    }

    /// [`FieldLimit::check`] for a field nested under `at` (the error names `at.field`).
    pub fn check_at<T: Bounded>(&self, at: &str, v: T) -> Result<T, ApiError> {
        Ok(self.range().check(format!("{at}.{}", self.field), v)?)
    }

    /// Checks a list's length against a [`Rule::Items`] or [`Rule::Each`] limit.
    pub fn check_len(&self, n: usize) -> Result<(), ApiError> {
        let (Rule::Items { min, max } | Rule::Each { min, max, .. }) = self.rule else {
            panic!("{} is not a list limit", self.field)
        };
        if n < min || n > max {
            return Err(ApiError::invalid(
                self.field,
                format!("must hold {min} to {max} items, got {n}"),
            ));
        }
        Ok(())
    }

    /// Checks a list against a [`Rule::Each`] limit: its length, then every item (errors name
    /// `field[i]`).
    pub fn check_each<T: Bounded>(&self, items: &[T]) -> Result<(), ApiError> {
        let Rule::Each { range, .. } = self.rule else {
            panic!("{} is not a list-of-numbers limit", self.field)
        };
        self.check_len(items.len())?;
        for (i, &v) in items.iter().enumerate() {
            range.check(format!("{}[{i}]", self.field), v)?;
        }
        Ok(())
    }

    /// Checks a matrix against a [`Rule::Matrix`] limit; returns (columns, rows).
    pub fn check_matrix(&self, rows: &[Vec<f32>]) -> Result<(usize, usize), ApiError> {
        self.check_matrix_at(self.field, rows)
    }

    /// [`FieldLimit::check_matrix`] naming the field `name` in errors.
    pub fn check_matrix_at(
        &self,
        name: &str,
        rows: &[Vec<f32>],
    ) -> Result<(usize, usize), ApiError> {
        let Rule::Matrix { max } = self.rule else {
            panic!("{} is not a matrix limit", self.field)
        };
        check_matrix(name, rows, max)
    }

    /// The JSON Schema keywords of the rule, to merge into the field's schema.
    pub fn keywords(&self) -> Map<String, Value> {
        let mut k = Map::new();
        match self.rule {
            Rule::Number(r) => return number_keywords(r),
            Rule::Items { min, max } => {
                k.insert("minItems".into(), json!(min));
                k.insert("maxItems".into(), json!(max));
            }
            Rule::Matrix { max } => {
                k.insert("minItems".into(), json!(1));
                k.insert("maxItems".into(), json!(max));
                k.insert(
                    "items".into(),
                    json!({"type": "array", "items": {"type": "number"}, "minItems": 1, "maxItems": max}),
                );
            }
            Rule::Grid { max, cells } => {
                k.insert("minItems".into(), json!(1));
                k.insert("maxItems".into(), json!(max));
                let mut row = Map::new();
                row.insert("minItems".into(), json!(1));
                row.insert("maxItems".into(), json!(max));
                row.insert("items".into(), Value::Object(number_keywords(cells)));
                k.insert("items".into(), Value::Object(row));
            }
            Rule::Values(values) => {
                k.insert("enum".into(), json!(values));
            }
            Rule::Each { range, min, max } => {
                k.insert("minItems".into(), json!(min));
                k.insert("maxItems".into(), json!(max));
                k.insert("items".into(), Value::Object(number_keywords(range)));
            }
        }
        k
    }
}

/// `minimum` / `exclusiveMinimum` and `maximum` / `exclusiveMaximum` of `r`.
fn number_keywords(r: Range) -> Map<String, Value> {
    let num = |v: f64| {
        if r.integer || v.fract() == 0.0 && v.abs() < 1e15 {
            json!(v as i64)
        } else {
            json!(v)
        }
    };
    let mut k = Map::new();
    let lo = if r.min_open {
        "exclusiveMinimum"
    } else {
        "minimum"
    };
    k.insert(lo.into(), num(r.min));
    let hi = if r.max_open {
        "exclusiveMaximum"
    } else {
        "maximum"
    };
    k.insert(hi.into(), num(r.max));
    k
}

/// A wire type whose fields have limits.
pub trait Limited: ToSchema {
    /// The limits of its own fields (nested types list theirs in their own impl).
    const LIMITS: &'static [FieldLimit];
    /// Groups of fields of which exactly one must be given (`table` or `points`); the
    /// document states each group as a `oneOf` of `required` lists.
    const ONE_OF: &'static [&'static [&'static str]] = &[];
    /// Groups of fields of which at most one may be given (`mask` or `shape`); the document
    /// states each as `not: {required: [...]}` for every pair.
    const AT_MOST_ONE: &'static [&'static [&'static str]] = &[];
}

/// The limits of one component schema.
#[derive(Debug, Clone)]
pub struct ComponentLimits {
    /// The component's name in the document.
    pub name: Cow<'static, str>,
    /// Its fields' limits.
    pub fields: &'static [FieldLimit],
    /// [`Limited::ONE_OF`].
    pub one_of: &'static [&'static [&'static str]],
    /// [`Limited::AT_MOST_ONE`].
    pub at_most_one: &'static [&'static [&'static str]],
}

/// The [`ComponentLimits`] of `T`.
pub fn of<T: Limited>() -> ComponentLimits {
    ComponentLimits {
        name: T::name(),
        fields: T::LIMITS,
        one_of: T::ONE_OF,
        at_most_one: T::AT_MOST_ONE,
    }
}

/// `ApiError` unless exactly one of `given` (field name, whether given) is set.
pub fn exactly_one(given: &[(&str, bool)]) -> Result<(), ApiError> {
    let names: Vec<&str> = given.iter().map(|g| g.0).collect();
    match given.iter().filter(|g| g.1).count() {
        1 => Ok(()),
        0 => Err(ApiError::invalid(
            names[0],
            format!("give exactly one of {}", names.join(", ")),
        )),
        _ => Err(ApiError::invalid(
            given
                .iter()
                .filter(|g| g.1)
                .nth(1)
                .map_or(names[0], |g| g.0),
            format!("give only one of {}", names.join(", ")),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords_follow_the_range() {
        let k = FieldLimit::number("sigma", Range::positive(100.0)).keywords();
        assert_eq!(
            Value::Object(k),
            json!({"exclusiveMinimum": 0, "maximum": 100})
        );
        let k = FieldLimit::number("t", Range::closed(-0.5, 1.0)).keywords();
        assert_eq!(Value::Object(k), json!({"minimum": -0.5, "maximum": 1}));
        let k = FieldLimit::items("steps", 1, 32).keywords();
        assert_eq!(Value::Object(k), json!({"minItems": 1, "maxItems": 32}));
        let k = FieldLimit::each("target", Range::positive(10.0), 3, 3).keywords();
        assert_eq!(
            Value::Object(k),
            json!({"minItems": 3, "maxItems": 3, "items": {"exclusiveMinimum": 0, "maximum": 10}})
        );
    }

    #[test]
    fn checks_name_the_field() {
        let l = FieldLimit::number("size", Range::int(1, 255));
        assert_eq!(l.check(5usize).unwrap(), 5);
        let e = l.check_at("footprint", 0usize).unwrap_err();
        assert_eq!(e.errors[0].field, "footprint.size");
        let e = FieldLimit::items("steps", 1, 32).check_len(0).unwrap_err();
        assert_eq!(e.errors[0].field, "steps");
        let rgb = FieldLimit::each("target", Range::positive(10.0), 3, 3);
        assert!(rgb.check_each(&[1.0f32, 2.0, 3.0]).is_ok());
        let e = rgb.check_each(&[1.0f32, 0.0, 3.0]).unwrap_err();
        assert_eq!(e.errors[0].field, "target[1]");
        assert!(e.errors[0].message.contains("(0, 10]"));
        let e = rgb.check_each(&[1.0f32]).unwrap_err();
        assert_eq!(e.errors[0].field, "target");
    }
}
