//! Image textures: 8-bit texels of one to four channels (grey, grey +
//! alpha, RGB, RGBA) kept 8-bit in memory, decoded at lookup — through a
//! 256-entry sRGB table for colour channels (base colour, emission) or as
//! plain code/255 for data channels (metallic-roughness, normals, alpha) —
//! filtered nearest or bilinearly in decoded space, with glTF's wrap modes.
//!
//! An [`Image`] holds the texels and is shared by `Arc` between the
//! textures (an image with a sampler) that use it, so a file's image is
//! decoded once however many materials and samplers refer to it.
//!
//! Texture coordinates follow glTF: (0, 0) is the top-left corner of the
//! image, u goes right and v goes down; texel (i, j) covers
//! [i/w, (i+1)/w] × [j/h, (j+1)/h]. A [`UvTransform`] (glTF's
//! `KHR_texture_transform`) maps coordinates before the lookup.

use glam::{Vec2, Vec4};
use std::sync::{Arc, LazyLock};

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

/// How the channels of a texel are decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// Colour: RGB through the sRGB transfer function, alpha linear.
    Srgb,
    /// Data: every channel code/255.
    Linear,
}

/// 8-bit texels, row by row from the top, `channels` bytes each.
#[derive(Debug)]
pub struct Image {
    width: u32,
    height: u32,
    channels: u8,
    texels: Vec<u8>,
}

impl Image {
    /// `None` unless there are w·h·channels bytes, w, h > 0 and 1 to 4
    /// channels.
    pub fn new(width: u32, height: u32, channels: u8, texels: Vec<u8>) -> Option<Self> {
        ((1..=4).contains(&channels)
            && width > 0
            && height > 0
            && texels.len() == width as usize * height as usize * channels as usize)
            .then_some(Image {
                width,
                height,
                channels,
                texels,
            })
    }

    pub fn size(&self) -> [u32; 2] {
        [self.width, self.height]
    }

    pub fn channels(&self) -> u8 {
        self.channels
    }

    pub fn memory_bytes(&self) -> usize {
        self.texels.len()
    }

    /// The mean of every texel, decoded (RGBA).
    pub fn mean(&self, encoding: Encoding) -> Vec4 {
        let n = (self.width as usize * self.height as usize) as f64;
        let mut acc = [0.0f64; 4];
        for i in 0..self.width as usize * self.height as usize {
            let t = self.decode(i, encoding);
            for k in 0..4 {
                acc[k] += t[k] as f64;
            }
        }
        Vec4::from_array(acc.map(|a| (a / n) as f32))
    }

    /// Texel `i` (row-major), decoded to RGBA: grey fills RGB, a missing
    /// alpha is 1.
    #[inline]
    fn decode(&self, i: usize, encoding: Encoding) -> Vec4 {
        let c = self.channels as usize;
        let t = &self.texels[i * c..i * c + c];
        let (rgb, a) = match c {
            1 => ([t[0]; 3], 255),
            2 => ([t[0]; 3], t[1]),
            3 => ([t[0], t[1], t[2]], 255),
            _ => ([t[0], t[1], t[2]], t[3]),
        };
        let lin = |b: u8| b as f32 * (1.0 / 255.0);
        match encoding {
            Encoding::Srgb => {
                let lut = &*SRGB_TO_LINEAR;
                Vec4::new(
                    lut[rgb[0] as usize],
                    lut[rgb[1] as usize],
                    lut[rgb[2] as usize],
                    lin(a),
                )
            }
            Encoding::Linear => Vec4::new(lin(rgb[0]), lin(rgb[1]), lin(rgb[2]), lin(a)),
        }
    }
}

/// An image with a sampler: wrap modes and a filter.
#[derive(Clone, Debug)]
pub struct Texture {
    pub image: Arc<Image>,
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

/// glTF's `KHR_texture_transform`: uv' = T(offset) · R(rotation) ·
/// S(scale) · uv, as the 2×3 matrix [a c e; b d f] (columns).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvTransform {
    pub m: [f32; 6],
}

impl UvTransform {
    pub fn new(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> Self {
        let (s, c) = rotation.sin_cos();
        // glTF rotates counter-clockwise in uv space with v pointing down:
        // R = [cos sin; −sin cos].
        UvTransform {
            m: [
                c * scale[0],
                -s * scale[0],
                s * scale[1],
                c * scale[1],
                offset[0],
                offset[1],
            ],
        }
    }

    #[inline]
    pub fn apply(&self, uv: Vec2) -> Vec2 {
        let m = &self.m;
        Vec2::new(
            m[0] * uv.x + m[2] * uv.y + m[4],
            m[1] * uv.x + m[3] * uv.y + m[5],
        )
    }
}

impl Texture {
    /// A texture of a new image (see [`Image::new`]).
    pub fn new(
        width: u32,
        height: u32,
        channels: u8,
        texels: Vec<u8>,
        wrap: [Wrap; 2],
        filter: Filter,
    ) -> Option<Self> {
        Some(Texture {
            image: Arc::new(Image::new(width, height, channels, texels)?),
            wrap,
            filter,
        })
    }

    pub fn size(&self) -> [u32; 2] {
        self.image.size()
    }

    /// Bytes of its image (shared images count once per texture).
    pub fn memory_bytes(&self) -> usize {
        self.image.memory_bytes()
    }

    /// Decoded RGBA of texel (x, y), wrapped.
    #[inline]
    fn texel(&self, x: i64, y: i64, encoding: Encoding) -> Vec4 {
        let img = &*self.image;
        let x = wrap(x, img.width, self.wrap[0]);
        let y = wrap(y, img.height, self.wrap[1]);
        img.decode(y * img.width as usize + x, encoding)
    }

    /// Decoded RGBA at texture coordinates `uv`.
    #[inline]
    pub fn lookup(&self, uv: Vec2, encoding: Encoding) -> Vec4 {
        if !uv.is_finite() {
            return self.texel(0, 0, encoding);
        }
        let [w, h] = self.image.size();
        // Texel centres are at (i + ½)/w.
        let x = uv.x as f64 * w as f64;
        let y = uv.y as f64 * h as f64;
        match self.filter {
            Filter::Nearest => self.texel(x.floor() as i64, y.floor() as i64, encoding),
            Filter::Bilinear => {
                let (x, y) = (x - 0.5, y - 0.5);
                let (x0, y0) = (x.floor(), y.floor());
                let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
                let (x0, y0) = (x0 as i64, y0 as i64);
                let t = |dx, dy| self.texel(x0 + dx, y0 + dy, encoding);
                let top = t(0, 0) * (1.0 - fx) + t(1, 0) * fx;
                let bottom = t(0, 1) * (1.0 - fx) + t(1, 1) * fx;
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
    use glam::Vec3;

    fn tex(filter: Filter, wrap: Wrap) -> Texture {
        // 2×1: black, white.
        Texture::new(2, 1, 3, vec![0, 0, 0, 255, 255, 255], [wrap; 2], filter).unwrap()
    }

    fn rgb(t: &Texture, u: f32, v: f32) -> glam::Vec3 {
        t.lookup(Vec2::new(u, v), Encoding::Srgb).truncate()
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
        assert_eq!(rgb(&t, 0.25, 0.5), Vec3::ZERO);
        assert_eq!(rgb(&t, 0.75, 0.5), Vec3::ONE);
        // Repeat: 1.25 is 0.25.
        assert_eq!(rgb(&t, 1.25, 0.5), Vec3::ZERO);
        assert_eq!(rgb(&t, -0.25, 0.5), Vec3::ONE);
    }

    #[test]
    fn bilinear_blends_in_linear_light() {
        let t = tex(Filter::Bilinear, Wrap::Clamp);
        // At texel centres: the texels themselves.
        assert_eq!(rgb(&t, 0.25, 0.5), Vec3::ZERO);
        assert_eq!(rgb(&t, 0.75, 0.5), Vec3::ONE);
        // Half way between the centres: the mean of the linear values.
        assert!((rgb(&t, 0.5, 0.5) - Vec3::splat(0.5)).abs().max_element() < 1e-6);
        // Clamped beyond the edge.
        assert_eq!(rgb(&t, 1.5, 0.5), Vec3::ONE);
        assert_eq!(rgb(&t, -3.0, 0.5), Vec3::ZERO);
        // Repeat wraps the blend across the edge: at u = 0 the two texels
        // meet.
        let r = tex(Filter::Bilinear, Wrap::Repeat);
        assert!((rgb(&r, 0.0, 0.5) - Vec3::splat(0.5)).abs().max_element() < 1e-6);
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

    #[test]
    fn data_channels_are_not_linearized_and_grey_fills_rgb() {
        // One texel: grey 128 with alpha 64.
        let t = Texture::new(1, 1, 2, vec![128, 64], [Wrap::Clamp; 2], Filter::Nearest).unwrap();
        let d = t.lookup(Vec2::splat(0.5), Encoding::Linear);
        assert_eq!(
            d,
            Vec4::new(128.0 / 255.0, 128.0 / 255.0, 128.0 / 255.0, 64.0 / 255.0)
        );
        let c = t.lookup(Vec2::splat(0.5), Encoding::Srgb);
        assert_eq!(c.x, SRGB_TO_LINEAR[128]);
        assert_eq!(c.w, 64.0 / 255.0, "alpha is linear in a colour texture too");
        assert_eq!(t.memory_bytes(), 2, "texels stay 8-bit");
    }

    #[test]
    fn texture_transform_is_offset_rotation_scale() {
        // glTF's own example matrix: translation · rotation · scale.
        let tr = UvTransform::new([0.5, 0.25], std::f32::consts::FRAC_PI_2, [2.0, 3.0]);
        // (1, 0) scaled to (2, 0), rotated by +90° in glTF's sense to
        // (0, −2), offset to (0.5, −1.75).
        let p = tr.apply(Vec2::new(1.0, 0.0));
        assert!((p - Vec2::new(0.5, -1.75)).length() < 1e-6, "{p}");
        // (0, 1) scaled to (0, 3), rotated to (3, 0), offset (3.5, 0.25).
        let q = tr.apply(Vec2::new(0.0, 1.0));
        assert!((q - Vec2::new(3.5, 0.25)).length() < 1e-6, "{q}");
        // The extension's own example: offset (0, 1), a quarter turn and
        // half scale use the lower-left quadrant of the image.
        let ex = UvTransform::new([0.0, 1.0], std::f32::consts::FRAC_PI_2, [0.5, 0.5]);
        for (uv, want) in [
            ((0.0, 0.0), (0.0, 1.0)),
            ((1.0, 0.0), (0.0, 0.5)),
            ((1.0, 1.0), (0.5, 0.5)),
            ((0.0, 1.0), (0.5, 1.0)),
        ] {
            let got = ex.apply(Vec2::new(uv.0, uv.1));
            assert!(
                (got - Vec2::new(want.0, want.1)).length() < 1e-6,
                "{uv:?}: {got}"
            );
        }
        let id = UvTransform::new([0.0; 2], 0.0, [1.0; 2]);
        assert_eq!(id.apply(Vec2::new(0.3, 0.7)), Vec2::new(0.3, 0.7));
    }
}
