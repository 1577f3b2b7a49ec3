//! Image textures: 8-bit sRGB texels, linearized through a 256-entry table
//! at lookup (3 bytes a texel instead of 12 for f32 RGB), filtered nearest
//! or bilinearly in linear space, with glTF's wrap modes.
//!
//! Texture coordinates follow glTF: (0, 0) is the top-left corner of the
//! image, u goes right and v goes down; texel (i, j) covers
//! [i/w, (i+1)/w] × [j/h, (j+1)/h].

use glam::{Vec2, Vec3};
use std::sync::LazyLock;

/// What happens outside [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    Repeat,
    Clamp,
    Mirror,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    Nearest,
    Bilinear,
}

/// An sRGB image held as 8-bit RGB.
#[derive(Clone, Debug)]
pub struct Texture {
    width: u32,
    height: u32,
    texels: Vec<[u8; 3]>,
    pub wrap: [Wrap; 2],
    pub filter: Filter,
}

/// The sRGB transfer function, inverted, for each 8-bit code.
static SRGB_TO_LINEAR: LazyLock<[f32; 256]> = LazyLock::new(|| {
    let mut t = [0.0f32; 256];
    for (i, v) in t.iter_mut().enumerate() {
        *v = srgb_to_linear(i as f64 / 255.0) as f32;
    }
    t
});

/// IEC 61966-2-1.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

impl Texture {
    /// `texels` row by row from the top; `None` unless there are w·h of
    /// them and w, h > 0.
    pub fn new(
        width: u32,
        height: u32,
        texels: Vec<[u8; 3]>,
        wrap: [Wrap; 2],
        filter: Filter,
    ) -> Option<Self> {
        (width > 0 && height > 0 && texels.len() == width as usize * height as usize).then_some(
            Texture {
                width,
                height,
                texels,
                wrap,
                filter,
            },
        )
    }

    pub fn size(&self) -> [u32; 2] {
        [self.width, self.height]
    }

    pub fn memory_bytes(&self) -> usize {
        self.texels.len() * 3
    }

    /// Linear RGB of texel (x, y), wrapped.
    #[inline]
    fn texel(&self, x: i64, y: i64) -> Vec3 {
        let x = wrap(x, self.width, self.wrap[0]);
        let y = wrap(y, self.height, self.wrap[1]);
        let [r, g, b] = self.texels[y * self.width as usize + x];
        let lut = &*SRGB_TO_LINEAR;
        Vec3::new(lut[r as usize], lut[g as usize], lut[b as usize])
    }

    /// Linear RGB at texture coordinates `uv`.
    #[inline]
    pub fn lookup(&self, uv: Vec2) -> Vec3 {
        if !uv.is_finite() {
            return self.texel(0, 0);
        }
        // Texel centres are at (i + ½)/w.
        let x = uv.x as f64 * self.width as f64;
        let y = uv.y as f64 * self.height as f64;
        match self.filter {
            Filter::Nearest => self.texel(x.floor() as i64, y.floor() as i64),
            Filter::Bilinear => {
                let (x, y) = (x - 0.5, y - 0.5);
                let (x0, y0) = (x.floor(), y.floor());
                let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
                let (x0, y0) = (x0 as i64, y0 as i64);
                let top = self.texel(x0, y0) * (1.0 - fx) + self.texel(x0 + 1, y0) * fx;
                let bottom = self.texel(x0, y0 + 1) * (1.0 - fx) + self.texel(x0 + 1, y0 + 1) * fx;
                top * (1.0 - fy) + bottom * fy
            }
        }
    }
}

#[inline]
fn wrap(i: i64, n: u32, mode: Wrap) -> usize {
    let n = n as i64;
    (match mode {
        Wrap::Clamp => i.clamp(0, n - 1),
        Wrap::Repeat => i.rem_euclid(n),
        Wrap::Mirror => {
            let p = i.rem_euclid(2 * n);
            if p < n {
                p
            } else {
                2 * n - 1 - p
            }
        }
    }) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tex(filter: Filter, wrap: Wrap) -> Texture {
        // 2×1: black, white.
        Texture::new(2, 1, vec![[0, 0, 0], [255, 255, 255]], [wrap; 2], filter).unwrap()
    }

    #[test]
    fn srgb_table_matches_the_standard() {
        assert_eq!(SRGB_TO_LINEAR[0], 0.0);
        assert_eq!(SRGB_TO_LINEAR[255], 1.0);
        // 128/255 is 0.2158605 in linear light.
        assert!((SRGB_TO_LINEAR[128] - 0.215_860_5).abs() < 1e-6);
        assert!((SRGB_TO_LINEAR[10] as f64 - 10.0 / 255.0 / 12.92).abs() < 1e-9);
    }

    #[test]
    fn nearest_picks_the_texel_under_uv() {
        let t = tex(Filter::Nearest, Wrap::Repeat);
        assert_eq!(t.lookup(Vec2::new(0.25, 0.5)), Vec3::ZERO);
        assert_eq!(t.lookup(Vec2::new(0.75, 0.5)), Vec3::ONE);
        // Repeat: 1.25 is 0.25.
        assert_eq!(t.lookup(Vec2::new(1.25, 0.5)), Vec3::ZERO);
        assert_eq!(t.lookup(Vec2::new(-0.25, 0.5)), Vec3::ONE);
    }

    #[test]
    fn bilinear_blends_in_linear_light() {
        let t = tex(Filter::Bilinear, Wrap::Clamp);
        // At texel centres: the texels themselves.
        assert_eq!(t.lookup(Vec2::new(0.25, 0.5)), Vec3::ZERO);
        assert_eq!(t.lookup(Vec2::new(0.75, 0.5)), Vec3::ONE);
        // Half way between the centres: the mean of the linear values.
        assert!(
            (t.lookup(Vec2::new(0.5, 0.5)) - Vec3::splat(0.5))
                .abs()
                .max_element()
                < 1e-6
        );
        // Clamped beyond the edge.
        assert_eq!(t.lookup(Vec2::new(1.5, 0.5)), Vec3::ONE);
        assert_eq!(t.lookup(Vec2::new(-3.0, 0.5)), Vec3::ZERO);
        // Repeat wraps the blend across the edge: at u = 0 the two texels
        // meet.
        let r = tex(Filter::Bilinear, Wrap::Repeat);
        assert!(
            (r.lookup(Vec2::new(0.0, 0.5)) - Vec3::splat(0.5))
                .abs()
                .max_element()
                < 1e-6
        );
    }

    #[test]
    fn mirror_reflects_at_each_edge() {
        assert_eq!(
            (0..8)
                .map(|i| wrap(i - 4, 2, Wrap::Mirror))
                .collect::<Vec<_>>(),
            vec![0, 1, 1, 0, 0, 1, 1, 0]
        );
        assert_eq!(wrap(-1, 3, Wrap::Clamp), 0);
        assert_eq!(wrap(-1, 3, Wrap::Repeat), 2);
    }
}
