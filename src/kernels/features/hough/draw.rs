//! Overlays: detected lines and circles drawn on an RGB copy of the image.

use std::f32::consts::PI;

use super::{HoughCircle, HoughLine};
use crate::kernels::Image;

/// An RGB copy of `img` for drawing on: gray or two-channel images show channel 0 as gray,
/// three or more channels keep the first three.
fn rgb_base(img: &Image) -> Image {
    let cn = img.channels();
    let mut out = Image::zeros(img.width(), img.height(), 3);
    for (o, p) in out
        .data_mut()
        .chunks_exact_mut(3)
        .zip(img.data().chunks_exact(cn))
    {
        if cn >= 3 {
            o.copy_from_slice(&p[..3]);
        } else {
            o.fill(p[0]);
        }
    }
    out
}

fn put(img: &mut Image, x: f32, y: f32, color: [f32; 3]) {
    let (x, y) = (x.round(), y.round());
    if x >= 0.0 && y >= 0.0 && (x as usize) < img.width() && (y as usize) < img.height() {
        for (c, v) in color.iter().enumerate() {
            img.set(x as usize, y as usize, c, *v);
        }
    }
}

/// `img` as RGB with each line drawn 1 px wide in red (`[1, 0, 0]`), clipped to the image.
pub fn draw_lines_overlay(img: &Image, lines: &[HoughLine]) -> Image {
    let mut out = rgb_base(img);
    let (w, h) = (img.width() as f32, img.height() as f32);
    for l in lines {
        let (c, s) = (l.theta.cos(), l.theta.sin());
        if s.abs() >= c.abs() {
            // Closer to horizontal: one pixel per column.
            for x in 0..img.width() {
                let y = (l.rho - x as f32 * c) / s;
                if (-0.5..h - 0.5).contains(&y) {
                    put(&mut out, x as f32, y, [1.0, 0.0, 0.0]);
                }
            }
        } else {
            for y in 0..img.height() {
                let x = (l.rho - y as f32 * s) / c;
                if (-0.5..w - 0.5).contains(&x) {
                    put(&mut out, x, y as f32, [1.0, 0.0, 0.0]);
                }
            }
        }
    }
    out
}

/// `img` as RGB with each circle drawn 1 px wide in green (`[0, 1, 0]`) and its centre as a red
/// 3x3 cross, clipped to the image.
pub fn draw_circles_overlay(img: &Image, circles: &[HoughCircle]) -> Image {
    let mut out = rgb_base(img);
    for c in circles {
        let n = ((4.0 * PI * c.radius.max(1.0)).ceil() as usize).clamp(8, 1 << 20);
        for k in 0..n {
            let a = 2.0 * PI * k as f32 / n as f32;
            put(
                &mut out,
                c.x + c.radius * a.cos(),
                c.y + c.radius * a.sin(),
                [0.0, 1.0, 0.0],
            );
        }
        for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
            put(&mut out, c.x + dx, c.y + dy, [1.0, 0.0, 0.0]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlays_are_rgb_and_mark_pixels() {
        let img = Image::filled(20, 10, 1, 0.5);
        let o = draw_lines_overlay(
            &img,
            &[HoughLine {
                rho: 4.0,
                theta: 0.0,
                votes: 1,
            }],
        );
        assert_eq!((o.dims(), o.channels()), ((20, 10), 3));
        assert_eq!((o.get(4, 3, 0), o.get(4, 3, 1)), (1.0, 0.0));
        assert_eq!(o.get(5, 3, 0), 0.5);
        let o = draw_circles_overlay(
            &img,
            &[HoughCircle {
                x: 10.0,
                y: 5.0,
                radius: 3.0,
                votes: 1,
            }],
        );
        assert_eq!(o.get(13, 5, 1), 1.0);
        assert_eq!(o.get(10, 5, 0), 1.0);
    }
}
