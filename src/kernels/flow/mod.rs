//! Optical flow: Lucas-Kanade, Horn-Schunck, coarse-to-fine robust methods.
