//! Shading: photometric stereo, integration of normals to depth, Lambertian rendering.
//!
//! # Frame
//! Normals and light directions share one right-handed frame: `x` to the right, `y` **up**
//! (against image rows, which grow downwards), `z` towards the camera (orthographic viewer at
//! `+z`). A light direction points from the surface towards the light. `depth` `Z(x, y)` is the
//! surface height along `+z` in pixel units (larger is nearer), defined up to a constant.
//!
//! A surface `z = Z` has the normal `n ~ (-dZ/dx, -dZ/dy_up, 1)`. With image rows `r` growing
//! downwards (`dy_up = -dr`), the gradients in image coordinates are
//!
//! `g_x = dZ/dx = -n_x / n_z`, `g_r = dZ/dr = +n_y / n_z`,
//!
//! and conversely `n = (-g_x, g_r, 1) / |(-g_x, g_r, 1)|` ([`normals_from_depth`]).
//!
//! # Layout
//! - [`photometric`]: per-pixel least-squares Lambertian photometric stereo with shadows and
//!   saturation excluded per pixel; light calibration from a chrome ball.
//! - [`integrate`]: normals to gradients to depth: Frankot-Chellappa (Fourier projection on
//!   integrable surfaces) and masked weighted least squares by conjugate gradients.
//! - [`render`]: Lambertian rendering, normals from depth, and a PLY mesh of a depth map.

pub mod integrate;
pub mod photometric;
pub mod render;

pub use integrate::{
    Gradients, IntegrateMethod, IntegrateParams, Integrated, frankot_chellappa,
    gradients_from_normals, integrate, integrate_cg,
};
pub use photometric::{
    ChromeBall, PhotometricParams, PhotometricStereo, calibrate_lights, check_lights,
    photometric_stereo,
};
pub use render::{PlyFormat, depth_mesh_ply, normals_from_depth, render_lambertian, shade};

#[cfg(test)]
mod tests;
