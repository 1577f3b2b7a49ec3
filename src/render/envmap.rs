//! Environment maps: an HDR picture of the world at infinity, in the
//! equirectangular (latitude–longitude) layout, sampled in proportion to
//! the light it sends.
//!
//! # The mapping
//!
//! A unit direction d = (x, y, z) in the map's frame (+Y up) has polar angle
//! θ from +Y and azimuth φ, and image coordinates
//!
//! ```text
//! u = φ / 2π = atan2(x, −z) / 2π   (wrapped into [0, 1))
//! v = θ / π                        (θ ∈ [0, π])
//! d = (sin θ sin φ, cos θ, −sin θ cos φ)
//! ```
//!
//! so the left edge of the image (u = 0) looks along −Z, u = ¼ along +X,
//! u = ½ along +Z and u = ¾ along −X; the top row (v = 0) is straight up
//! (+Y), the bottom row straight down. This is Mitsuba 3's `envmap`
//! convention (checked against Mitsuba 3.9.1's `eval`). Texel (i, j) —
//! column i from the left, row j from the top of a W × H image — covers
//! u ∈ [i/W, (i+1)/W), v ∈ [j/H, (j+1)/H), and its radiance is constant
//! there: the lookup is nearest-texel, the same function in sampling and in
//! evaluation. (Mitsuba interpolates bilinearly between texel values placed
//! at u = (i + ½)/W, as here, and v = j/(H − 1), so the two differ within a
//! texel, by at most half a texel.)
//!
//! # Sampling
//!
//! The density is piecewise constant over (u, v): texel (i, j) is chosen
//! with probability proportional to its luminance times the mean of sin θ
//! over its row — its luminance × its solid angle — by a marginal
//! distribution over rows and a conditional one within each row, then a
//! point uniformly inside it. In solid angle, dω = 2π² sin θ du dv, so
//!
//! ```text
//! pdf(ω) = p(u, v) / (2π² sin θ).
//! ```
//!
//! The cumulative tables are integers: each row and each texel gets a share
//! of 2²⁴ units, the resolution of a random number in [0, 1) (the samplers
//! give multiples of 2⁻²⁴ or finer), and every texel that is not black gets
//! at least one unit. So every texel with light is reachable, whatever the
//! contrast of the map (a sun 10⁸ times the sky), and the pdf is computed
//! from the very widths sampling uses: sampling and pdf agree exactly. Black
//! texels have width 0: never sampled, pdf 0. The poles (sin θ = 0) have pdf
//! 0 and are never returned by sampling, so nothing divides by a zero pdf.
//!
//! Memory: 12 bytes per texel for the radiance (f32 RGB) and 4 for the
//! distribution (one u32 per texel, one per row): 128 MiB for 4096 × 2048.

use super::geometry::luminance;
use glam::{DVec3, Mat3, Vec2, Vec3};
use rayon::prelude::*;
use std::f64::consts::PI;
use std::sync::Arc;

/// The largest map accepted, in texels per side.
pub const MAX_WIDTH: usize = 16384;
pub const MAX_HEIGHT: usize = 8192;

/// Units of probability in a cumulative table: 2²⁴.
const UNITS: u32 = 1 << 24;

/// Why a map could not be made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapError {
    pub message: String,
    /// Over [`MAX_WIDTH`] × [`MAX_HEIGHT`].
    pub too_large: bool,
}

impl MapError {
    fn bad(message: impl Into<String>) -> Self {
        MapError {
            message: message.into(),
            too_large: false,
        }
    }
}

impl std::fmt::Display for MapError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// The file formats a map may come in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// OpenEXR, half or full float.
    Exr,
    /// Radiance RGBE (`.hdr`).
    Hdr,
}

impl Format {
    /// The format a file name's extension names (`.exr`, `.hdr`, any case).
    pub fn of_name(name: &str) -> Option<Format> {
        let lower = name.to_ascii_lowercase();
        if lower.ends_with(".exr") {
            Some(Format::Exr)
        } else if lower.ends_with(".hdr") {
            Some(Format::Hdr)
        } else {
            None
        }
    }
}

/// An equirectangular map with its sampling distribution, immutable once
/// built and shared by `Arc` between every scene that uses it.
pub struct EnvMap {
    width: usize,
    height: usize,
    /// Linear RGB, row-major, the top row (v = 0, +Y) first.
    texels: Vec<[f32; 3]>,
    /// Per row, where each texel's share of [`UNITS`] ends (all zero for a
    /// black row).
    conditional: Vec<u32>,
    /// Where each row's share of [`UNITS`] ends (all zero for a black map).
    marginal: Vec<u32>,
    /// The radiance averaged over the sphere (weighted by solid angle).
    mean: Vec3,
}

impl std::fmt::Debug for EnvMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvMap")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("mean", &self.mean)
            .finish_non_exhaustive()
    }
}

/// A direction sampled on the map (in the map's frame).
#[derive(Clone, Copy, Debug)]
pub struct MapSample {
    pub d: Vec3,
    pub radiance: Vec3,
    /// Solid-angle density, > 0.
    pub pdf: f32,
}

impl EnvMap {
    /// A map from linear RGB texels, row-major from the top row. Negative
    /// values (ringing of a resampled photograph) are clamped to 0; NaN and
    /// infinite values are errors.
    pub fn from_texels(
        width: usize,
        height: usize,
        mut texels: Vec<[f32; 3]>,
    ) -> Result<EnvMap, MapError> {
        check_size(width, height)?;
        if texels.len() != width * height {
            return Err(MapError::bad(format!(
                "{} texels for a {width}×{height} map",
                texels.len()
            )));
        }
        if let Some(k) = texels.iter().position(|t| t.iter().any(|c| !c.is_finite())) {
            return Err(MapError::bad(format!(
                "texel ({}, {}) (column, row from the top) is not a finite number: {:?}",
                k % width,
                k / width,
                texels[k]
            )));
        }
        for t in &mut texels {
            for c in t.iter_mut() {
                *c = c.max(0.0);
            }
        }
        let (w, h) = (width, height);
        // Mean of sin θ over each row: (cos θ0 − cos θ1) / Δθ, and the
        // row's share of the sphere's solid angle, (cos θ0 − cos θ1) / 2.
        let band = |j: usize| {
            let t0 = PI * j as f64 / h as f64;
            let t1 = PI * (j + 1) as f64 / h as f64;
            // cos t0 − cos t1 without cancellation.
            2.0 * (0.5 * (t0 + t1)).sin() * (0.5 * (t1 - t0)).sin()
        };
        let mut conditional = vec![0u32; w * h];
        let rows: Vec<(f64, [f64; 3])> = conditional
            .par_chunks_mut(w)
            .zip(texels.par_chunks(w))
            .enumerate()
            .map(|(j, (cdf, row))| {
                let lum: Vec<f64> = row
                    .iter()
                    .map(|t| luminance(Vec3::from_array(*t)) as f64)
                    .collect();
                quantize(&lum, cdf);
                let sum: f64 = lum.iter().sum();
                let mut rgb = [0.0f64; 3];
                for t in row {
                    for k in 0..3 {
                        rgb[k] += t[k] as f64;
                    }
                }
                let b = band(j);
                // Row weight: Σ luminance × mean sin θ of the row.
                (sum * b / (PI / h as f64), rgb.map(|c| c * b))
            })
            .collect();
        let mut marginal = vec![0u32; h];
        quantize(&rows.iter().map(|r| r.0).collect::<Vec<_>>(), &mut marginal);
        // Mean radiance: Σ L Ω / 4π with Ω = (2π / W)(cos θ0 − cos θ1).
        let mut mean = DVec3::ZERO;
        for (_, rgb) in &rows {
            mean += DVec3::from_array(*rgb);
        }
        let mean = (mean * (2.0 * PI / w as f64) / (4.0 * PI)).as_vec3();
        Ok(EnvMap {
            width,
            height,
            texels,
            conditional,
            marginal,
            mean,
        })
    }

    /// Decodes an EXR or Radiance HDR file in memory. Its size is checked
    /// from the header before any pixel is read; a truncated or malformed
    /// file is an error, never a panic.
    pub fn decode(bytes: &[u8], format: Format) -> Result<EnvMap, MapError> {
        let decoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match format {
            Format::Exr => decode_exr(bytes),
            Format::Hdr => decode_hdr(bytes),
        }))
        .unwrap_or_else(|_| Err(MapError::bad("the decoder failed on a malformed file")))?;
        let (w, h, texels) = decoded;
        EnvMap::from_texels(w, h, texels)
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Texel (i, j): column i, row j from the top.
    pub fn texel(&self, i: usize, j: usize) -> Vec3 {
        Vec3::from_array(self.texels[j * self.width + i])
    }

    /// The radiance averaged over the sphere.
    pub fn mean(&self) -> Vec3 {
        self.mean
    }

    /// Bytes held: radiance and distribution.
    pub fn memory_bytes(&self) -> usize {
        self.texels.len() * std::mem::size_of::<[f32; 3]>() + self.distribution_bytes()
    }

    /// Bytes of the sampling distribution alone.
    pub fn distribution_bytes(&self) -> usize {
        (self.conditional.len() + self.marginal.len()) * std::mem::size_of::<u32>()
    }

    /// The texel a direction (in the map's frame, any length) falls in.
    #[inline]
    fn texel_of(&self, d: Vec3) -> (usize, usize) {
        let mut u = d.x.atan2(-d.z) * (0.5 / std::f32::consts::PI);
        if u < 0.0 {
            u += 1.0;
        }
        // θ from atan2, accurate near the poles (acos is not).
        let theta = (d.x * d.x + d.z * d.z).sqrt().atan2(d.y);
        let v = theta * std::f32::consts::FRAC_1_PI;
        let i = ((u * self.width as f32) as usize).min(self.width - 1);
        let j = ((v * self.height as f32) as usize).min(self.height - 1);
        (i, j)
    }

    /// The radiance seen along `d` (the map's frame).
    #[inline]
    pub fn lookup(&self, d: Vec3) -> Vec3 {
        let (i, j) = self.texel_of(d);
        self.texel(i, j)
    }

    /// Width of entry `k` of a cumulative table, as a probability.
    #[inline]
    fn share(cdf: &[u32], k: usize) -> f64 {
        let lo = if k == 0 { 0 } else { cdf[k - 1] };
        (cdf[k] - lo) as f64 / UNITS as f64
    }

    /// The solid-angle density [`EnvMap::sample`] has at the unit direction
    /// `d` (the map's frame): 0 on black texels and at the poles.
    #[inline]
    pub fn pdf(&self, d: Vec3) -> f32 {
        let sin_theta = (d.x * d.x + d.z * d.z).sqrt() as f64;
        if sin_theta <= 0.0 {
            return 0.0;
        }
        let (i, j) = self.texel_of(d);
        let row = &self.conditional[j * self.width..(j + 1) * self.width];
        let p = Self::share(&self.marginal, j) * Self::share(row, i);
        (p * (self.width * self.height) as f64 / (2.0 * PI * PI * sin_theta)) as f32
    }

    /// A direction (the map's frame) with density proportional to the
    /// texels' luminance × solid angle, its radiance and its pdf; None for a
    /// black map or a sample on a pole.
    #[inline]
    pub fn sample(&self, u: Vec2) -> Option<MapSample> {
        let (j, fy, pj) = pick(&self.marginal, u.y)?;
        let row = &self.conditional[j * self.width..(j + 1) * self.width];
        let (i, fx, pi) = pick(row, u.x)?;
        let theta = PI * (j as f64 + fy) / self.height as f64;
        let phi = 2.0 * PI * (i as f64 + fx) / self.width as f64;
        let (sin_t, cos_t) = theta.sin_cos();
        if sin_t <= 0.0 {
            return None;
        }
        let (sin_p, cos_p) = phi.sin_cos();
        let d = DVec3::new(sin_t * sin_p, cos_t, -sin_t * cos_p).as_vec3();
        let pdf = (pj * pi * (self.width * self.height) as f64 / (2.0 * PI * PI * sin_t)) as f32;
        if !(pdf > 0.0 && pdf.is_finite()) {
            return None;
        }
        Some(MapSample {
            d,
            radiance: self.texel(i, j),
            pdf,
        })
    }
}

/// Chooses an entry of a cumulative table with one random number: the
/// entry, the position inside it in [0, 1), and its probability. None when
/// the table is all zero.
///
/// The position is the unit the number fell in, plus where in that unit,
/// shifted by half a unit (mod 1): still uniform for a uniform number, but
/// a multiple of 2⁻²⁴ — what most samplers give — lands in the middle of
/// a unit, never on an edge. (Else an entry of one unit would be sampled on
/// its edge only: row 0's edge is the pole.)
#[inline]
fn pick(cdf: &[u32], u: f32) -> Option<(usize, f64, f64)> {
    let total = *cdf.last()?;
    if total == 0 {
        return None;
    }
    let t = (u as f64).clamp(0.0, 1.0) * UNITS as f64;
    let k = (t as u32).min(UNITS - 1);
    // The first entry ending after k: never one of width 0.
    let i = cdf.partition_point(|&c| c <= k);
    let lo = if i == 0 { 0 } else { cdf[i - 1] };
    let width = cdf[i] - lo;
    let within = (t - k as f64).clamp(0.0, 1.0);
    let within = if within < 0.5 {
        within + 0.5
    } else {
        within - 0.5
    };
    let f = (((k - lo) as f64 + within) / width as f64).clamp(0.0, 1.0 - f64::EPSILON);
    Some((i, f, width as f64 / UNITS as f64))
}

/// Fills `cdf` with where each entry's share of [`UNITS`] ends, in
/// proportion to `weights` (≥ 0); all zero when every weight is. Each
/// positive weight gets at least one unit. Shares are the exact ones
/// rounded down, the units left over going to the largest remainders, so
/// each is within one unit of exact — except that the units given to
/// entries whose exact share is below one are taken back from the widest
/// entries (at most one unit per entry of the table in all).
fn quantize(weights: &[f64], cdf: &mut [u32]) {
    let positive = weights.iter().filter(|&&x| x > 0.0).count();
    let total: f64 = weights.iter().filter(|&&x| x > 0.0).sum();
    if positive == 0 || !(total > 0.0 && total.is_finite()) {
        cdf.fill(0);
        return;
    }
    debug_assert!(positive <= UNITS as usize);
    let mut width = vec![0u32; weights.len()];
    // (remainder, entry) of the positive entries.
    let mut rest: Vec<(f64, usize)> = Vec::with_capacity(positive);
    let mut given: i64 = 0;
    for (k, &x) in weights.iter().enumerate() {
        if x > 0.0 {
            let exact = x / total * UNITS as f64;
            width[k] = (exact.floor() as u32).max(1);
            given += width[k] as i64;
            rest.push((exact - width[k] as f64, k));
        }
    }
    let mut left = UNITS as i64 - given;
    if left > 0 {
        // Σ ⌊exact⌋ > UNITS − positive, so one unit each to the `left`
        // largest remainders is enough (ties by position, for determinism).
        rest.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        for &(_, k) in rest.iter().take(left as usize) {
            width[k] += 1;
        }
        left = 0;
    }
    if left < 0 {
        // Units given to the tiny entries: taken from the widest, one at a
        // time round the widest first, none going below one unit.
        let mut order: Vec<usize> = rest.iter().map(|r| r.1).collect();
        order.sort_unstable_by(|&a, &b| width[b].cmp(&width[a]).then(a.cmp(&b)));
        while left < 0 {
            let mut took = false;
            for &k in &order {
                if left == 0 {
                    break;
                }
                if width[k] > 1 {
                    width[k] -= 1;
                    left += 1;
                    took = true;
                }
            }
            if !took {
                break; // cannot happen: positive ≤ UNITS
            }
        }
    }
    let mut acc = 0u32;
    for (c, w) in cdf.iter_mut().zip(&width) {
        acc += w;
        *c = acc;
    }
    debug_assert_eq!(acc, UNITS);
}

fn check_size(width: usize, height: usize) -> Result<(), MapError> {
    if width == 0 || height == 0 {
        return Err(MapError::bad(format!(
            "the map is {width}×{height}: it has no texels"
        )));
    }
    if width > MAX_WIDTH || height > MAX_HEIGHT {
        return Err(MapError {
            message: format!(
                "the map is {width}×{height}, over the limit of {MAX_WIDTH}×{MAX_HEIGHT}"
            ),
            too_large: true,
        });
    }
    Ok(())
}

type Decoded = (usize, usize, Vec<[f32; 3]>);

fn decode_exr(bytes: &[u8]) -> Result<Decoded, MapError> {
    use exr::prelude::*;
    let bad = |e: exr::error::Error| MapError::bad(format!("not a readable EXR file: {e}"));
    // The header first: refuse absurd sizes before anything is allocated.
    let meta =
        exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(bytes), false).map_err(bad)?;
    let Some(header) = meta.headers.first() else {
        return Err(MapError::bad("the EXR file has no image in it"));
    };
    let size = header.layer_size;
    check_size(size.width(), size.height())?;
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgba_channels(
            |size: Vec2<usize>, _: &RgbaChannels| {
                (
                    size.width(),
                    vec![[0.0f32; 3]; size.width() * size.height()],
                )
            },
            |(w, px): &mut (usize, Vec<[f32; 3]>),
             pos: Vec2<usize>,
             (r, g, b, _a): (f32, f32, f32, f32)| {
                px[pos.y() * *w + pos.x()] = [r, g, b];
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .map_err(bad)?;
    let layer = img.layer_data;
    let size = layer.size;
    check_size(size.width(), size.height())?;
    Ok((size.width(), size.height(), layer.channel_data.pixels.1))
}

fn decode_hdr(bytes: &[u8]) -> Result<Decoded, MapError> {
    use image::codecs::hdr::HdrDecoder;
    use image::ImageDecoder;
    let bad =
        |e: image::ImageError| MapError::bad(format!("not a readable Radiance HDR file: {e}"));
    let dec = HdrDecoder::new(std::io::Cursor::new(bytes)).map_err(bad)?;
    let (w, h) = dec.dimensions();
    let (w, h) = (w as usize, h as usize);
    check_size(w, h)?;
    let mut buf = vec![0u8; w * h * 12];
    dec.read_image(&mut buf).map_err(bad)?;
    let texels = buf
        .chunks_exact(12)
        .map(|c| {
            let f = |k: usize| f32::from_ne_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect();
    Ok((w, h, texels))
}

/// An environment map as a light: the shared map, a scale and a rotation
/// from the map's frame to the world.
#[derive(Clone, Debug)]
pub struct MapLight {
    pub map: Arc<EnvMap>,
    pub scale: f32,
    to_world: Mat3,
    to_map: Mat3,
}

impl MapLight {
    /// `to_world` must be a rotation (orthonormal, determinant +1).
    pub fn new(map: Arc<EnvMap>, scale: f32, to_world: Mat3) -> Self {
        MapLight {
            map,
            scale,
            to_world,
            to_map: to_world.transpose(),
        }
    }

    /// The radiance arriving from direction `d` (world space).
    #[inline]
    pub fn radiance(&self, d: Vec3) -> Vec3 {
        self.map.lookup(self.to_map * d) * self.scale
    }

    /// The radiance averaged over the sphere.
    pub fn mean_radiance(&self) -> Vec3 {
        self.map.mean() * self.scale
    }

    /// A direction to the map (world space), its radiance and pdf.
    #[inline]
    pub fn sample(&self, u: Vec2) -> Option<(Vec3, Vec3, f32)> {
        let s = self.map.sample(u)?;
        Some((
            (self.to_world * s.d).normalize(),
            s.radiance * self.scale,
            s.pdf,
        ))
    }

    /// The density [`MapLight::sample`] has at unit direction `d` (world).
    #[inline]
    pub fn pdf(&self, d: Vec3) -> f32 {
        self.map.pdf((self.to_map * d).normalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::sampler::Pcg;
    use crate::render::warp::chi2;

    // Šidák over the χ² tests of this file that must pass.
    const ALPHA: f64 = 0.01 / 2.0;

    /// A map from a function of (column, row).
    fn map_of(w: usize, h: usize, f: impl Fn(usize, usize) -> [f32; 3]) -> EnvMap {
        let texels = (0..w * h).map(|k| f(k % w, k / w)).collect();
        EnvMap::from_texels(w, h, texels).unwrap()
    }

    /// A map of some structure: a gradient, random texels, black texels
    /// (a whole row of them too) and a small patch `bright` times the rest.
    fn structured(w: usize, h: usize, black: bool, bright: f32) -> EnvMap {
        let mut rng = Pcg::new(11);
        let noise: Vec<f32> = (0..w * h).map(|_| rng.next_f32()).collect();
        map_of(w, h, |i, j| {
            if black && (j == 3 || (i + 2 * j) % 7 == 0) {
                return [0.0; 3];
            }
            if (i, j) == (w / 3, h / 3) || (i, j) == (w / 3 + 1, h / 3) {
                return [bright, 0.9 * bright, 0.8 * bright];
            }
            let n = noise[j * w + i];
            [n, 0.5 * n + j as f32 / h as f32, 0.2]
        })
    }

    /// The direction of polar angle θ (from +Y) and azimuth φ.
    fn dir(theta: f64, phi: f64) -> Vec3 {
        DVec3::new(
            theta.sin() * phi.sin(),
            theta.cos(),
            -theta.sin() * phi.cos(),
        )
        .as_vec3()
    }

    /// The test's own inverse of [`dir`], in f64: (u, v).
    fn uv_of(d: Vec3) -> (f64, f64) {
        let d = d.as_dvec3();
        let mut u = d.x.atan2(-d.z) / (2.0 * PI);
        if u < 0.0 {
            u += 1.0;
        }
        (u, d.x.hypot(d.z).atan2(d.y) / PI)
    }

    #[test]
    fn the_mapping_is_mitsubas() {
        // One distinct colour per texel of a 4×2 map: the texel seen along
        // each axis (Mitsuba 3's envmap: u = atan2(x, −z)/2π, v = θ/π).
        let m = map_of(4, 2, |i, j| [i as f32, j as f32, 1.0]);
        let seen = |d: Vec3| {
            let t = m.lookup(d);
            (t.x as usize, t.y as usize)
        };
        let e = 0.01;
        // Just right of u = 0 (−Z), in the upper half: column 0, row 0.
        assert_eq!(seen(Vec3::new(e, 0.1, -1.0)), (0, 0));
        assert_eq!(seen(Vec3::new(1.0, 0.1, e)), (1, 0)); // u = ¼ + ε: +X
        assert_eq!(seen(Vec3::new(e, -0.1, 1.0)), (1, 1)); // u = ½ − ε: +Z, lower half
        assert_eq!(seen(Vec3::new(-e, 0.1, 1.0)), (2, 0)); // u = ½ + ε
        assert_eq!(seen(Vec3::new(-1.0, 0.1, -e)), (3, 0)); // u = ¾ + ε: −X
        assert_eq!(seen(Vec3::new(-e, 0.1, -1.0)), (3, 0)); // just left of u = 1
                                                            // At the poles only the row means anything.
        assert_eq!(seen(Vec3::Y).1, 0);
        assert_eq!(seen(Vec3::NEG_Y).1, 1);
        for (theta, phi) in [(0.3, 0.1), (2.0, 4.0), (1.0, 6.2)] {
            let i = (phi / (2.0 * PI) * 4.0) as usize;
            let j = (theta / PI * 2.0) as usize;
            assert_eq!(seen(dir(theta, phi)), (i, j));
        }
    }

    #[test]
    fn sampling_matches_its_pdf_chi2_in_directions() {
        // Bins of equal solid angle about +z (warp's χ² test), the map
        // rotated so that they cut across its texels at odd angles; the
        // expected counts integrate the pdf over each bin.
        let light = MapLight::new(
            Arc::new(structured(32, 16, false, 5.0)),
            1.0,
            Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 0.7),
        );
        let p = chi2::test_directions(|u| light.sample(u).map(|s| s.0), |w| light.pdf(w), 200_000);
        assert!(p > ALPHA, "p = {p}");
    }

    #[test]
    fn sampling_matches_its_pdf_chi2_in_texels() {
        // Bins of (u, v) that do not line up with the texels (24 × 12 over
        // a 32 × 16 map with black texels, a black row and a patch 50×
        // brighter), the samples binned by the test's own inverse mapping.
        // pdf dω = pdf · 2π² sin θ du dv, and the map is constant over a
        // texel, so a bin's expected count is exact: Σ over the texels it
        // overlaps of pdf (at the texel's centre) × 2π² sin θ × the area of
        // the overlap.
        let m = structured(32, 16, true, 50.0);
        let (w, h) = (m.width(), m.height());
        let (bu, bv) = (24usize, 12usize);
        let n = 1_000_000;
        let mut observed = vec![0.0f64; bu * bv];
        let mut rng = Pcg::new(0x5eed);
        for _ in 0..n {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            if let Some(s) = m.sample(u) {
                let (a, b) = uv_of(s.d);
                let (x, y) = (
                    ((a * bu as f64) as usize).min(bu - 1),
                    ((b * bv as f64) as usize).min(bv - 1),
                );
                observed[y * bu + x] += 1.0;
            }
        }
        let overlap = |a0: f64, a1: f64, b0: f64, b1: f64| (a1.min(b1) - a0.max(b0)).max(0.0);
        let mut expected = vec![0.0f64; bu * bv];
        for j in 0..h {
            for i in 0..w {
                let (theta, phi) = (
                    PI * (j as f64 + 0.5) / h as f64,
                    2.0 * PI * (i as f64 + 0.5) / w as f64,
                );
                let p_uv = m.pdf(dir(theta, phi)) as f64 * 2.0 * PI * PI * theta.sin();
                let (u0, u1) = (i as f64 / w as f64, (i + 1) as f64 / w as f64);
                let (v0, v1) = (j as f64 / h as f64, (j + 1) as f64 / h as f64);
                for y in 0..bv {
                    for x in 0..bu {
                        let ou = overlap(u0, u1, x as f64 / bu as f64, (x + 1) as f64 / bu as f64);
                        let ov = overlap(v0, v1, y as f64 / bv as f64, (y + 1) as f64 / bv as f64);
                        expected[y * bu + x] += p_uv * ou * ov * n as f64;
                    }
                }
            }
        }
        let p = chi2::pooled_p_value(&observed, &expected);
        assert!(p > ALPHA, "p = {p}");
    }

    #[test]
    fn chi2_sees_a_missing_jacobian() {
        // The test has the power to fail: the same samples against a pdf
        // without the 1/sin θ of the Jacobian (renormalized: for a constant
        // map ∫ pdf sin θ dω ≈ π/4).
        let m = map_of(16, 8, |_, _| [1.0; 3]);
        let p = chi2::test_directions(
            |u| m.sample(u).map(|s| Vec3::new(s.d.z, s.d.x, s.d.y)),
            |w| {
                let d = Vec3::new(w.y, w.z, w.x);
                m.pdf(d) * (d.x * d.x + d.z * d.z).sqrt() * 4.0 / std::f32::consts::PI
            },
            200_000,
        );
        assert!(p < 1e-6, "p = {p}");
    }

    #[test]
    fn pdf_integrates_to_one_and_follows_luminance_times_solid_angle() {
        let m = structured(32, 16, true, 1e4);
        // ∫ pdf dω = ∫∫ pdf sin θ dθ dφ over the sphere, by the midpoint
        // rule on a grid 8× finer than the texels.
        let (nt, np) = (16 * 8, 32 * 8);
        let (dt, dp) = (PI / nt as f64, 2.0 * PI / np as f64);
        let mut sum = 0.0f64;
        for a in 0..nt {
            let theta = (a as f64 + 0.5) * dt;
            for b in 0..np {
                let phi = (b as f64 + 0.5) * dp;
                sum += m.pdf(dir(theta, phi)) as f64 * theta.sin() * dt * dp;
            }
        }
        assert!((sum - 1.0).abs() < 1e-5, "∫ pdf dω = {sum}");
        // Each texel's probability, pdf × 2π² sin θ × its (u, v) area, is
        // its luminance × solid angle over the map's total, to the rounding
        // of the integer shares (a unit of 2⁻²⁴ in the row and in the
        // texel, and one more for the least share every lit entry gets);
        // black texels have pdf 0.
        let (w, h) = (m.width(), m.height());
        let omega = |j: usize| {
            let (t0, t1) = (PI * j as f64 / h as f64, PI * (j + 1) as f64 / h as f64);
            (t0.cos() - t1.cos()) * 2.0 * PI / w as f64
        };
        let total: f64 = (0..w * h)
            .map(|k| luminance(m.texel(k % w, k / w)) as f64 * omega(k / w))
            .sum();
        for j in 0..h {
            for i in 0..w {
                let theta = PI * (j as f64 + 0.5) / h as f64;
                let d = dir(theta, 2.0 * PI * (i as f64 + 0.5) / w as f64);
                let got = m.pdf(d) as f64 * 2.0 * PI * PI * theta.sin() / (w * h) as f64;
                let want = luminance(m.texel(i, j)) as f64 * omega(j) / total;
                if want == 0.0 {
                    assert_eq!(got, 0.0, "black texel ({i}, {j})");
                } else {
                    let tol = 4.0 / UNITS as f64 + 1e-6 * want;
                    assert!(
                        (got - want).abs() < tol,
                        "texel ({i}, {j}): probability {got:e}, expected {want:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn every_texel_with_light_is_reached_at_any_contrast() {
        // A sun 10¹² times the sky: with float tables the sky's share would
        // round to nothing. Here every lit texel has a pdf > 0, and a
        // random number in its shares reaches it.
        let (w, h) = (64, 32);
        let m = map_of(w, h, |i, j| {
            if (i, j) == (10, 5) {
                [1e12; 3]
            } else if (i + j) % 5 == 0 {
                [0.0; 3]
            } else {
                [1.0 + (j * w + i) as f32 / 64.0; 3]
            }
        });
        // The first random number of a texel's shares and of its row's
        // (exact in f32, as every multiple of 2⁻²⁴ in [0, 1) is) reaches
        // it, inside it — also a row of one unit at the pole.
        let first = |cdf: &[u32], k: usize| {
            let lo = if k == 0 { 0 } else { cdf[k - 1] };
            lo as f32 / UNITS as f32
        };
        for j in 0..h {
            let row = &m.conditional[j * w..(j + 1) * w];
            for i in 0..w {
                let lit = m.texel(i, j) != Vec3::ZERO;
                let d = dir(
                    PI * (j as f64 + 0.5) / h as f64,
                    2.0 * PI * (i as f64 + 0.5) / w as f64,
                );
                assert_eq!(m.pdf(d) > 0.0, lit, "texel ({i}, {j})");
                if lit {
                    let s = m
                        .sample(Vec2::new(first(row, i), first(&m.marginal, j)))
                        .unwrap_or_else(|| panic!("texel ({i}, {j}): no sample"));
                    // Every lit texel has its own radiance.
                    assert_eq!(s.radiance, m.texel(i, j), "texel ({i}, {j}) not reached");
                    let (a, b) = uv_of(s.d);
                    // (To the rounding of an f32 direction: the first unit
                    // of a wide row is within 10⁻⁷ of its edge.)
                    let inside =
                        |x: f64, k: usize| x > k as f64 - 1e-5 && x < (k + 1) as f64 + 1e-5;
                    assert!(
                        inside(a * w as f64, i) && inside(b * h as f64, j),
                        "texel ({i}, {j}): sampled at ({a}, {b})"
                    );
                }
            }
        }
        // Random samples: the pdf sampling reports is the pdf of the
        // direction.
        let mut rng = Pcg::new(3);
        for _ in 0..100_000 {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            let s = m.sample(u).unwrap();
            let rel = (s.pdf / m.pdf(s.d) - 1.0).abs();
            assert!(rel < 1e-3, "sample pdf {} vs pdf {}", s.pdf, m.pdf(s.d));
        }
    }

    #[test]
    fn black_maps_and_poles_give_no_sample_and_no_pdf() {
        let m = map_of(8, 4, |_, _| [0.0; 3]);
        assert!(m.sample(Vec2::new(0.3, 0.6)).is_none());
        assert_eq!(m.pdf(Vec3::X), 0.0);
        assert_eq!(m.mean(), Vec3::ZERO);
        let m = map_of(8, 4, |_, _| [1.0; 3]);
        assert_eq!(m.pdf(Vec3::Y), 0.0);
        assert_eq!(m.pdf(Vec3::NEG_Y), 0.0);
        // The north pole itself (v = 0: half a unit into row 0, see
        // `pick`) is never returned.
        assert!(m.sample(Vec2::new(0.5, 0.5 / UNITS as f32)).is_none());
        let s = m.sample(Vec2::new(0.5, 1e-6)).unwrap();
        assert!(s.pdf.is_finite() && s.pdf > 0.0);
        // The mean of a constant map is the constant.
        assert!((m.mean() - Vec3::ONE).abs().max_element() < 1e-6);
        // Negative texels are clamped; NaN ones refused, by position.
        let m = map_of(2, 1, |i, _| [-1.0, i as f32, 0.0]);
        assert_eq!(m.texel(0, 0), Vec3::ZERO);
        let e = EnvMap::from_texels(2, 1, vec![[0.0; 3], [f32::NAN, 0.0, 0.0]]).unwrap_err();
        assert!(e.message.contains("(1, 0)"), "{e}");
        let e = EnvMap::from_texels(MAX_WIDTH + 1, 1, vec![]).unwrap_err();
        assert!(e.too_large, "{e}");
    }

    #[test]
    fn rotation_moves_the_light() {
        // A bright patch at +X in the map; rotated 90° about +Z it is seen
        // at +Y, and sampled there.
        let m = Arc::new(map_of(64, 32, |i, j| {
            if (i, j) == (16, 15) || (i, j) == (16, 16) {
                [100.0; 3]
            } else {
                [0.0; 3]
            }
        }));
        let plain = MapLight::new(m.clone(), 1.0, Mat3::IDENTITY);
        let turned = MapLight::new(m, 2.0, Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2));
        let x = Vec3::new(1.0, 0.0, 0.01).normalize();
        let y = Vec3::new(0.0, 1.0, 0.01).normalize();
        assert_eq!(plain.radiance(x), Vec3::splat(100.0));
        assert_eq!(plain.radiance(y), Vec3::ZERO);
        assert_eq!(turned.radiance(y), Vec3::splat(200.0));
        assert_eq!(turned.radiance(x), Vec3::ZERO);
        assert!((turned.pdf(y) / plain.pdf(x) - 1.0).abs() < 1e-5);
        let mut rng = Pcg::new(5);
        for _ in 0..1000 {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            let (wi, li, pdf) = turned.sample(u).unwrap();
            // The patch spans 5.6° × 11.2°.
            assert!(wi.dot(Vec3::Y) > 0.98, "{wi:?}");
            assert_eq!(li, Vec3::splat(200.0));
            assert!((pdf / turned.pdf(wi) - 1.0).abs() < 1e-3);
        }
    }

    #[test]
    fn quantized_shares_are_proportional_and_complete() {
        let w = [0.0, 1.0, 2.0, 0.0, 1e-12, 3.0];
        let mut cdf = [0u32; 6];
        quantize(&w, &mut cdf);
        assert_eq!(cdf[5], UNITS);
        let share = |k| EnvMap::share(&cdf, k);
        assert_eq!(share(0), 0.0);
        assert_eq!(share(3), 0.0);
        assert!(share(4) > 0.0);
        for (k, x) in [(1, 1.0), (2, 2.0), (5, 3.0)] {
            assert!((share(k) - x / 6.0).abs() < 2.0 / UNITS as f64);
        }
        let mut cdf = [7u32; 3];
        quantize(&[0.0; 3], &mut cdf);
        assert_eq!(cdf, [0; 3]);
        assert!(pick(&cdf, 0.5).is_none());
    }

    /// A tiny EXR and HDR file of a 4×2 map, for the decoders.
    fn files() -> (Vec<u8>, Vec<u8>) {
        let texels: Vec<[f32; 3]> = (0..8).map(|k| [k as f32, 1.0, 0.5]).collect();
        let img = crate::render::Image {
            width: 4,
            height: 2,
            data: texels.clone(),
        };
        let exr = crate::image::encode_exr(&img).unwrap();
        let mut hdr = Vec::new();
        let rgb: Vec<image::Rgb<f32>> = texels.iter().map(|t| image::Rgb(*t)).collect();
        image::codecs::hdr::HdrEncoder::new(&mut hdr)
            .encode(&rgb, 4, 2)
            .unwrap();
        (exr, hdr)
    }

    #[test]
    fn exr_and_hdr_files_decode() {
        let (exr, hdr) = files();
        for (bytes, fmt) in [(&exr, Format::Exr), (&hdr, Format::Hdr)] {
            let m = EnvMap::decode(bytes, fmt).unwrap();
            assert_eq!((m.width(), m.height()), (4, 2));
            for k in 0..8 {
                let t = m.texel(k % 4, k / 4);
                // RGBE keeps 8 bits of mantissa per texel.
                let tol = 0.01 * k.max(1) as f32;
                assert!(
                    (t - Vec3::new(k as f32, 1.0, 0.5)).abs().max_element() < tol,
                    "{fmt:?} {k}: {t:?}"
                );
            }
        }
        assert_eq!(Format::of_name("a/Sky.EXR"), Some(Format::Exr));
        assert_eq!(Format::of_name("sky.hdr"), Some(Format::Hdr));
        assert_eq!(Format::of_name("sky.png"), None);
    }

    #[test]
    fn truncated_and_corrupt_files_are_errors_not_panics() {
        let (exr, hdr) = files();
        for (bytes, fmt) in [(&exr, Format::Exr), (&hdr, Format::Hdr)] {
            for n in 0..bytes.len() {
                assert!(
                    EnvMap::decode(&bytes[..n], fmt).is_err(),
                    "{fmt:?} cut at {n}"
                );
            }
            // Every byte damaged in turn: an error or a map, never a panic.
            let mut rng = Pcg::new(9);
            for k in 0..bytes.len() {
                let mut b = bytes.to_vec();
                b[k] ^= 1 << (rng.next_u32() % 8);
                let _ = EnvMap::decode(&b, fmt);
            }
            assert!(EnvMap::decode(b"not an image at all", fmt).is_err());
        }
    }

    #[test]
    fn absurd_sizes_are_refused_from_the_header() {
        // A Radiance header claiming 10⁶ × 10⁶ texels, with no pixels.
        let hdr = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 1000000 +X 1000000\n";
        let e = EnvMap::decode(hdr, Format::Hdr).unwrap_err();
        assert!(e.too_large, "{e}");
        // An EXR whose data window says 100 000 × 2: a real file's header
        // patched (the box is four i32 after the name, the type and the
        // attribute's size).
        let (exr, _) = files();
        let key = b"dataWindow\0box2i\0";
        let at = exr.windows(key.len()).position(|w| w == key).unwrap() + key.len() + 4;
        let mut big = exr.clone();
        big[at + 8..at + 12].copy_from_slice(&99_999i32.to_le_bytes());
        let e = EnvMap::decode(&big, Format::Exr).unwrap_err();
        assert!(e.too_large, "{e}");
    }
}
