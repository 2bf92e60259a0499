//! The object's square crop, resampled to a fixed size: what every classical descriptor reads.

use glam::{Vec2, Vec3};

use super::{FeatureError, ViewInput};

/// A `size × size` crop around the object's mask, with the object centred and its longer side
/// filling `fill` of the crop. Every channel is an area average over the source pixels.
pub struct ObjectCrop {
    pub size: usize,
    /// Fraction of each cell covered by the object.
    pub mask: Vec<f32>,
    /// Linear-ish grey level in [0, 1] (mean of sRGB channels), averaged over object pixels.
    pub grey: Vec<f32>,
    /// sRGB colour in [0, 1] over object pixels.
    pub rgb: Vec<[f32; 3]>,
    /// Object depth relative to its nearest point, divided by the object's on-screen size in
    /// metres, so it is scale-free.
    pub rel_depth: Vec<f32>,
    /// Mean camera-space normal over object pixels (not renormalised).
    pub normal: Vec<Vec3>,
    /// Height / width of the mask's bounding box in pixels.
    pub aspect: f32,
}

impl ObjectCrop {
    pub fn new(view: &ViewInput<'_>, size: usize, fill: f32) -> Result<ObjectCrop, FeatureError> {
        view.check()?;
        let (w, h) = (view.width as usize, view.height as usize);
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        let mut zmin = f32::INFINITY;
        let mut any = false;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if view.mask[i] {
                    any = true;
                    lo = lo.min(Vec2::new(x as f32, y as f32));
                    hi = hi.max(Vec2::new(x as f32 + 1.0, y as f32 + 1.0));
                    if view.depth[i] > 0.0 {
                        zmin = zmin.min(view.depth[i]);
                    }
                }
            }
        }
        if !any {
            return Err(FeatureError::EmptyMask);
        }
        let extent = hi - lo;
        let side = extent.max_element() / fill;
        let origin = 0.5 * (lo + hi) - Vec2::splat(0.5 * side);
        let cell = side / size as f32;
        // Relief in units of the object's on-screen size: side_px · z / f metres.
        let zmin = if zmin.is_finite() { zmin } else { 1.0 };
        let relief_scale = view.focal_px.max(1e-3) / (zmin.max(1e-3) * side.max(1.0));
        let n = size * size;
        let mut crop = ObjectCrop {
            size,
            mask: vec![0.0; n],
            grey: vec![0.0; n],
            rgb: vec![[0.0; 3]; n],
            rel_depth: vec![0.0; n],
            normal: vec![Vec3::ZERO; n],
            aspect: extent.y / extent.x.max(1.0),
        };
        // Supersample each cell on a k × k lattice (at least one source pixel per sample).
        let k = (cell.ceil() as usize).clamp(1, 4);
        for cy in 0..size {
            for cx in 0..size {
                let (mut m, mut g, mut c, mut d, mut nn) = (0.0, 0.0, [0.0f32; 3], 0.0, Vec3::ZERO);
                let mut total = 0.0;
                for sy in 0..k {
                    for sx in 0..k {
                        let px = origin.x + (cx as f32 + (sx as f32 + 0.5) / k as f32) * cell;
                        let py = origin.y + (cy as f32 + (sy as f32 + 0.5) / k as f32) * cell;
                        total += 1.0;
                        if px < 0.0 || py < 0.0 || px >= w as f32 || py >= h as f32 {
                            continue;
                        }
                        let i = py as usize * w + px as usize;
                        if !view.mask[i] {
                            continue;
                        }
                        m += 1.0;
                        let p = &view.rgba[4 * i..4 * i + 3];
                        let rgb = [p[0] as f32 / 255.0, p[1] as f32 / 255.0, p[2] as f32 / 255.0];
                        g += (rgb[0] + rgb[1] + rgb[2]) / 3.0;
                        for ch in 0..3 {
                            c[ch] += rgb[ch];
                        }
                        if view.depth[i] > 0.0 {
                            d += (view.depth[i] - zmin) * relief_scale;
                        }
                        nn += view.normals[i];
                    }
                }
                let j = cy * size + cx;
                crop.mask[j] = m / total;
                if m > 0.0 {
                    crop.grey[j] = g / m;
                    crop.rgb[j] = c.map(|v| v / m);
                    crop.rel_depth[j] = d / m;
                    crop.normal[j] = nn / m;
                }
            }
        }
        Ok(crop)
    }
}
