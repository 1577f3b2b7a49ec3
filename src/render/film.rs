//! The film: per pixel, f64 sums of the radiance samples and of their
//! squares (48 bytes a pixel). Pixels are rendered in chunks of [`CHUNK`]
//! and every pixel of a chunk holds the same number of samples, so the count
//! is kept per chunk. From these a snapshot gives the mean
//! image and the per-pixel variance of that mean — the estimate of its own
//! error every render reports.
//!
//! The sample variance is an honest estimate of a pixel's error only when
//! its samples are independent. A render whose samples are not (stratified
//! and the QMC samplers, under a `target_error`) splits each pixel's
//! samples into two independently scrambled groups
//! ([`randomized_stream`](super::sampler::randomized_stream)) and the film
//! keeps, per pixel, the difference of the two groups' sums as well
//! ([`Film::diff`], 12 more bytes a pixel, 60 in all, paid only then): the
//! spread of the group means is what randomized QMC theory estimates the
//! error from.

use glam::Vec3;

#[derive(Clone, Copy, Debug, Default)]
pub struct Accum {
    pub sum: [f64; 3],
    pub sum2: [f64; 3],
}

impl Accum {
    #[inline(always)]
    pub fn add(&mut self, v: Vec3) {
        for (k, x) in v.to_array().into_iter().enumerate() {
            let x = x as f64;
            self.sum[k] += x;
            self.sum2[k] += x * x;
        }
    }
}

/// Pixels per parallel work item: a few rows of a small image, part of a row
/// of a large one.
pub const CHUNK: usize = 128;

#[derive(Clone, Debug)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Accum>,
    /// Samples in each chunk's pixels. They differ only when a pass was
    /// cancelled part way.
    pub chunk_spp: Vec<u32>,
    /// Samples in every pixel (the smallest chunk count).
    pub spp: u32,
    /// Per pixel and channel, Σ of group 0's samples − Σ of group 1's
    /// (sample index even, odd), for a render split into two independent
    /// randomizations; empty otherwise.
    pub diff: Vec<[f32; 3]>,
}

/// Adds sample `index`'s value to the difference of group sums (group
/// `index % 2`, as [`randomized_stream`](super::sampler::randomized_stream)
/// splits them).
#[inline(always)]
pub fn add_diff(diff: &mut [f32; 3], index: u32, v: Vec3) {
    let v = if index & 1 == 0 { v } else { -v };
    diff[0] += v.x;
    diff[1] += v.y;
    diff[2] += v.z;
}

/// The estimated variance of a pixel channel's mean from two independent
/// randomizations: `sum` over `n` samples, `diff` = S₀ − S₁ with group 0
/// holding ⌈n/2⌉ samples. With group means m_g, (m₀ − m₁)²·n₀n₁/n² is
/// unbiased for the variance of the mean when the groups are alike (a
/// group mean's variance inversely proportional to its count; exact for
/// equal halves, whatever the convergence rate). NaN under 2 samples.
#[inline]
pub fn grouped_variance(sum: f64, diff: f64, n: u32) -> f64 {
    if n < 2 {
        return f64::NAN;
    }
    let (n0, n1) = (n.div_ceil(2) as f64, (n / 2) as f64);
    let m0 = 0.5 * (sum + diff) / n0;
    let m1 = 0.5 * (sum - diff) / n1;
    let n = n as f64;
    (m0 - m1).powi(2) * n0 * n1 / (n * n)
}

/// An RGB float image, row-major, top row first.
#[derive(Clone, Debug)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<[f32; 3]>,
}

impl Image {
    pub fn new(width: u32, height: u32) -> Self {
        Image {
            width,
            height,
            data: vec![[0.0; 3]; (width * height) as usize],
        }
    }
}

/// The mean image and the variance of each pixel's mean.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub spp: u32,
    pub mean: Image,
    pub variance: Image,
}

/// Summary error estimates of a snapshot.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct ErrorEstimate {
    /// Mean over pixels and channels of the variance of the pixel mean: the
    /// MSE of the image, estimated from its own samples.
    pub mse: f64,
    /// √mse.
    pub rmse: f64,
    /// Mean of variance / (mean² + 0.01): the relative MSE.
    pub rel_mse: f64,
}

impl Film {
    pub fn new(width: u32, height: u32) -> Self {
        let n = (width * height) as usize;
        Film {
            width,
            height,
            pixels: vec![Accum::default(); n],
            chunk_spp: vec![0; n.div_ceil(CHUNK)],
            spp: 0,
            diff: Vec::new(),
        }
    }

    /// A film for a render split into two independent randomizations: it
    /// keeps the difference of the groups' sums too.
    pub fn grouped(width: u32, height: u32) -> Self {
        let mut f = Film::new(width, height);
        f.diff = vec![[0.0; 3]; f.pixels.len()];
        f
    }

    /// Whether the film's error estimate comes from two randomizations.
    pub fn is_grouped(&self) -> bool {
        !self.diff.is_empty()
    }

    /// Samples held by pixel `i`.
    #[inline]
    pub fn pixel_spp(&self, i: usize) -> u32 {
        self.chunk_spp[i / CHUNK]
    }

    /// Adds `n` samples to every chunk (after a complete pass).
    pub fn add_pass(&mut self, n: u32) {
        for c in &mut self.chunk_spp {
            *c += n;
        }
        self.spp += n;
    }

    /// Sets all chunk counts at once (for a film built by hand).
    pub fn set_spp(&mut self, n: u32) {
        self.chunk_spp.iter_mut().for_each(|c| *c = n);
        self.spp = n;
    }

    /// Samples in the whole film (Σ over pixels of their counts).
    pub fn total_samples(&self) -> u64 {
        self.chunk_spp
            .iter()
            .enumerate()
            .map(|(c, &n)| n as u64 * self.chunk_len(c) as u64)
            .sum()
    }

    /// Pixels in chunk `c` (the last may be short).
    pub fn chunk_len(&self, c: usize) -> usize {
        CHUNK.min(self.pixels.len() - c * CHUNK)
    }

    /// Sets `spp` to the count every pixel has (the smallest chunk count),
    /// after a pass that gave chunks different counts.
    pub fn settle_spp(&mut self) {
        self.spp = self.chunk_spp.iter().copied().min().unwrap_or(0);
    }

    /// Per chunk, Σ over its pixels and channels of n·V / (mean² + 0.01),
    /// V the estimated variance of the pixel's mean and n the chunk's count:
    /// the chunk's relative variance per sample, so its share of the image's
    /// relMSE is this / (n · 3 · pixels). V is s²/n, s² the unbiased sample
    /// variance, for a film of independent samples, and the spread of the
    /// two randomizations ([`grouped_variance`]) for a grouped one. NaN for
    /// a chunk under 2 samples.
    pub fn chunk_rel_variance(&self) -> Vec<f64> {
        self.chunk_rel_variance_by(self.is_grouped())
    }

    /// [`Film::chunk_rel_variance`] from the sample variance s² of each
    /// pixel, as if its samples were independent, even for a grouped film
    /// (whose pixels' s² has n − 1 degrees of freedom, where the groups'
    /// spread has one).
    pub fn chunk_rel_variance_iid(&self) -> Vec<f64> {
        self.chunk_rel_variance_by(false)
    }

    fn chunk_rel_variance_by(&self, grouped: bool) -> Vec<f64> {
        use rayon::prelude::*;
        self.pixels
            .par_chunks(CHUNK)
            .zip(self.chunk_spp.par_iter())
            .enumerate()
            .map(|(c, (px, &spp))| {
                if spp < 2 {
                    return f64::NAN;
                }
                let n = spp as f64;
                let mut total = 0.0;
                for (i, a) in px.iter().enumerate() {
                    for k in 0..3 {
                        let m = a.sum[k] / n;
                        let nv = if grouped {
                            let d = self.diff[c * CHUNK + i][k] as f64;
                            n * grouped_variance(a.sum[k], d, spp)
                        } else {
                            ((a.sum2[k] - n * m * m) / (n - 1.0)).max(0.0)
                        };
                        // The mean as the snapshot rounds it, so the two
                        // estimates agree.
                        let mf = (m as f32) as f64;
                        total += nv / (mf * mf + 0.01);
                    }
                }
                total
            })
            .collect()
    }

    /// The image's estimated relMSE: mean over pixels and channels of the
    /// variance of each pixel's mean (with each chunk's own count) over
    /// (mean² + 0.01), as [`Snapshot::error`] gives it, without building
    /// the images. NaN while a chunk has under 2 samples.
    pub fn estimated_rel_mse(&self) -> f64 {
        let per = self.chunk_rel_variance();
        let sum: f64 = per
            .iter()
            .zip(&self.chunk_spp)
            .map(|(s, &n)| s / n as f64)
            .sum();
        sum / (3 * self.pixels.len()) as f64
    }

    /// Mean and variance of the mean, per pixel and channel (in parallel:
    /// live frames take one per pass). A grouped film's variance is the
    /// spread of its two randomizations ([`grouped_variance`]): unbiased, and
    /// from one degree of freedom a pixel, so noisy pixel by pixel but
    /// accurate summed over an image.
    pub fn snapshot(&self) -> Snapshot {
        use rayon::prelude::*;
        let mut mean = Image::new(self.width, self.height);
        let mut variance = Image::new(self.width, self.height);
        let grouped = self.is_grouped();
        mean.data
            .par_chunks_mut(CHUNK)
            .zip(variance.data.par_chunks_mut(CHUNK))
            .zip(self.pixels.par_chunks(CHUNK).zip(self.chunk_spp.par_iter()))
            .enumerate()
            .for_each(|(c, ((m, v), (px, &spp)))| {
                if spp == 0 {
                    return;
                }
                let n = spp as f64;
                for (i, ((m, v), a)) in m.iter_mut().zip(v.iter_mut()).zip(px).enumerate() {
                    for k in 0..3 {
                        let mk = a.sum[k] / n;
                        // Saturate: values past f32's range (samples near
                        // f32::MAX) stay huge finite numbers, not ∞.
                        m[k] = (mk as f32).clamp(-f32::MAX, f32::MAX);
                        if spp > 1 {
                            let var = if grouped {
                                let d = self.diff[c * CHUNK + i][k] as f64;
                                grouped_variance(a.sum[k], d, spp)
                            } else {
                                // Unbiased sample variance, divided by n for
                                // the mean.
                                ((a.sum2[k] - n * mk * mk) / (n - 1.0)).max(0.0) / n
                            };
                            v[k] = (var as f32).min(f32::MAX);
                        }
                    }
                }
            });
        Snapshot {
            spp: self.spp,
            mean,
            variance,
        }
    }

    /// The mean image only.
    pub fn mean(&self) -> Image {
        let data = self
            .pixels
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let n = self.pixel_spp(i).max(1) as f64;
                [
                    (a.sum[0] / n) as f32,
                    (a.sum[1] / n) as f32,
                    (a.sum[2] / n) as f32,
                ]
            })
            .collect();
        Image {
            width: self.width,
            height: self.height,
            data,
        }
    }
}

impl Snapshot {
    pub fn error(&self) -> ErrorEstimate {
        if self.spp < 2 {
            return ErrorEstimate {
                mse: f64::NAN,
                rmse: f64::NAN,
                rel_mse: f64::NAN,
            };
        }
        let (mut mse, mut rel) = (0.0f64, 0.0f64);
        for (v, m) in self.variance.data.iter().zip(&self.mean.data) {
            for k in 0..3 {
                mse += v[k] as f64;
                rel += v[k] as f64 / ((m[k] as f64).powi(2) + 0.01);
            }
        }
        let n = (self.variance.data.len() * 3) as f64;
        ErrorEstimate {
            mse: mse / n,
            rmse: (mse / n).sqrt(),
            rel_mse: rel / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_accumulation_does_not_drift() {
        // 2·10⁶ samples of 0.1 (not exact in binary): f64 sums keep the mean
        // to ~1e-12, where an f32 sum would be off by percents.
        let mut film = Film::new(1, 1);
        let n = 2_000_000u32;
        for _ in 0..n {
            film.pixels[0].add(Vec3::splat(0.1));
        }
        film.set_spp(n);
        let s = film.snapshot();
        let m = s.mean.data[0][0] as f64;
        assert!((m - 0.1f32 as f64).abs() < 1e-9, "{m}");
        assert!(s.variance.data[0][0] < 1e-12);
        let mut f32_sum = 0.0f32;
        for _ in 0..n {
            f32_sum += 0.1;
        }
        assert!(
            (f32_sum / n as f32 - 0.1).abs() > 1e-3,
            "the f32 baseline should drift"
        );
    }

    #[test]
    fn grouped_variance_is_the_spread_of_the_two_group_means() {
        // Group 0 (even indices) 1, 3, 5; group 1 (odd) 2, 4: means 3 and 3,
        // no spread whatever the sample variance.
        let mut film = Film::grouped(1, 1);
        for (i, v) in [1.0f32, 2.0, 3.0, 4.0, 5.0].into_iter().enumerate() {
            film.pixels[0].add(Vec3::splat(v));
            add_diff(&mut film.diff[0], i as u32, Vec3::splat(v));
        }
        film.set_spp(5);
        assert_eq!(film.diff[0], [3.0; 3]);
        assert!(film.snapshot().variance.data[0][0].abs() < 1e-12);
        // Equal halves, means 1 and 3: (m₀ − m₁)²/4 = 1, the unbiased
        // variance of the mean of two independent group means.
        let v = grouped_variance(8.0, -4.0, 4);
        assert!((v - 1.0).abs() < 1e-12, "{v}");
        // Halves of 3 and 2 samples, means 2 and 4: (2)²·3·2/25.
        let v = grouped_variance(14.0, -2.0, 5);
        assert!((v - 4.0 * 6.0 / 25.0).abs() < 1e-12, "{v}");
        assert!(grouped_variance(1.0, 1.0, 1).is_nan());
    }

    #[test]
    fn variance_of_the_mean() {
        let mut film = Film::new(1, 1);
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            film.pixels[0].add(Vec3::splat(v));
        }
        film.set_spp(4);
        let s = film.snapshot();
        // Sample variance 5/3, of the mean 5/12.
        assert!((s.mean.data[0][0] - 2.5).abs() < 1e-6);
        assert!((s.variance.data[0][0] - 5.0 / 12.0).abs() < 1e-6);
    }
}
