//! Hough transforms: straight lines (rho/theta accumulator, [`lines`]) and circles
//! (gradient-directed voting, OpenCV's `HOUGH_GRADIENT` scheme, [`circles`]), plus overlay
//! drawing ([`draw`]).
//!
//! Coordinates follow [`Image`](crate::kernels::Image) and OpenCV: `x` to the right, `y` down,
//! origin at the centre of the top-left pixel, so pixel `(col, row)` sits at `(x, y) = (col, row)`.

pub mod circles;
pub mod draw;
pub mod lines;

pub use circles::{HoughCircle, HoughCirclesParams, hough_circles};
pub use draw::{draw_circles_overlay, draw_lines_overlay};
pub use lines::{HoughLine, HoughLines, HoughLinesParams, hough_lines};

/// Rounds to the nearest integer, ties to even (as `cvRound`), for `|v| < 2^22`: adding and
/// subtracting `1.5 * 2^23` leaves no fraction bits. Much faster than `f32::round_ties_even`
/// on baseline x86-64 (no SSE4.1 `roundss`).
#[inline(always)]
fn round_even(v: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (v + MAGIC) - MAGIC
}
