//! Procedural textures for the built-in library (rugs, paintings, screens), deterministic per seed.

use imaginarium_shared::mesh::Texture;
use rand::Rng;

fn canvas(size: u32, f: impl Fn(f32, f32) -> [f32; 3]) -> Texture {
    let mut rgba = Vec::with_capacity((size * size * 4) as usize);
    for y in 0..size {
        for x in 0..size {
            let c = f((x as f32 + 0.5) / size as f32, (y as f32 + 0.5) / size as f32);
            rgba.extend(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
            rgba.push(255);
        }
    }
    Texture {
        width: size,
        height: size,
        rgba,
    }
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Rug patterns: 0 stripes, 1 border with a central medallion, 2 concentric rings (round rugs).
pub fn rug(style: usize, a: [f32; 3], b: [f32; 3]) -> Texture {
    canvas(128, |u, v| match style {
        0 => {
            if ((v * 9.0) as i32) % 2 == 0 {
                a
            } else {
                b
            }
        }
        1 => {
            let edge = u.min(1.0 - u).min(v.min(1.0 - v));
            let d = ((u - 0.5).powi(2) + (v - 0.5).powi(2)).sqrt();
            if edge < 0.08 || (0.12..0.15).contains(&edge) || d < 0.18 {
                b
            } else {
                a
            }
        }
        _ => {
            let d = ((u - 0.5).powi(2) + (v - 0.5).powi(2)).sqrt();
            if ((d * 14.0) as i32) % 2 == 0 { a } else { b }
        }
    })
}

/// Paintings: 0 a landscape (sky, sun, hills), 1 colour-field blocks, 2 diagonal bands.
pub fn painting(style: usize, rng: &mut impl Rng) -> Texture {
    let hue = |rng: &mut dyn rand::RngCore| -> [f32; 3] {
        [
            rng.random_range(0.1..0.95),
            rng.random_range(0.1..0.95),
            rng.random_range(0.1..0.95),
        ]
    };
    let (c1, c2, c3) = (hue(rng), hue(rng), hue(rng));
    let hill_phase: f32 = rng.random_range(0.0..6.0);
    canvas(128, move |u, v| match style {
        0 => {
            let hill = 0.62 + 0.08 * (u * 7.0 + hill_phase).sin();
            let sun = ((u - 0.72).powi(2) + (v - 0.25).powi(2)).sqrt() < 0.09;
            if sun {
                [1.0, 0.85, 0.3]
            } else if v > hill {
                mix([0.2, 0.45, 0.2], [0.1, 0.25, 0.1], (v - hill) * 3.0)
            } else {
                mix([0.35, 0.55, 0.9], [0.85, 0.9, 1.0], v / hill)
            }
        }
        1 => {
            if v < 0.45 {
                c1
            } else if u < 0.6 {
                c2
            } else {
                c3
            }
        }
        _ => {
            let t = ((u + v) * 5.0).fract();
            if t < 0.33 {
                c1
            } else if t < 0.66 {
                c2
            } else {
                c3
            }
        }
    })
}

/// A television or monitor screen showing a dim scene, so the screen side reads as a screen.
pub fn screen() -> Texture {
    canvas(64, |u, v| {
        mix(
            [0.05, 0.08, 0.16],
            [0.2, 0.3, 0.45],
            (1.0 - v) * 0.6 + 0.2 * (u * 6.0).sin().abs(),
        )
    })
}
