//! Feature detection: Canny edges, Hough lines and circles, FAST and Harris corners, oriented
//! keypoints with steered binary descriptors (ORB-style), descriptor matching.

pub mod edges;
pub mod fast;
pub mod fast8;
pub mod gftt;
pub mod harris;
pub mod hough;
pub mod matching;
pub mod orb;

pub use edges::{CannyParams, canny};
pub use hough::{
    HoughCircle, HoughCirclesParams, HoughLine, HoughLines, HoughLinesParams, draw_circles_overlay,
    draw_lines_overlay, hough_circles, hough_lines,
};
pub use matching::{DescriptorMatch, MatchParams, match_descriptors};
pub use orb::{Descriptor, Detector, Features, Keypoint, OrbParams, detect_and_describe};
