//! Feature detection: Canny edges, Hough lines and circles.

pub mod edges;
pub mod hough;

pub use edges::{CannyParams, canny};
pub use hough::{
    HoughCircle, HoughCirclesParams, HoughLine, HoughLines, HoughLinesParams, draw_circles_overlay,
    draw_lines_overlay, hough_circles, hough_lines,
};
