//! Shared helpers of the statistical tests: render a scene to a snapshot,
//! and the z-test with a Šidák-corrected threshold (docs/testing.md).

use radiant::render::{self, NoObserver, PassOptions, Settings, Snapshot};
use serde_json::Value;

pub fn render_json(scene: &Value, settings: &Settings) -> (Snapshot, render::Progress) {
    let desc = radiant::scene::parse_value(scene).unwrap_or_else(|e| panic!("bad test scene: {e}"));
    let scene = radiant::scene::build(&desc, &Default::default()).unwrap();
    let out = render::render(&scene, settings, &PassOptions::default(), &mut NoObserver);
    (out.film.snapshot(), out.progress)
}

/// The two-sided z threshold for one of `tests` tests at family-wise `alpha`
/// (Šidák: per-test α' = 1 − (1 − α)^(1/tests)).
pub fn sidak_z(tests: usize, alpha: f64) -> f64 {
    let per = 1.0 - (1.0 - alpha).powf(1.0 / tests as f64);
    // Solve erfc(z/√2) = per by bisection.
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if erfc(mid / std::f64::consts::SQRT_2) > per {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Complementary error function (Numerical Recipes' erfcc, |rel err| < 1.2e-7).
pub fn erfc(x: f64) -> f64 {
    // The polynomial in Horner form, highest coefficient first.
    const C: [f64; 10] = [
        0.170_872_77,
        -0.822_152_23,
        1.488_515_87,
        -1.135_203_98,
        0.278_868_07,
        -0.186_288_06,
        0.096_784_18,
        0.374_091_96,
        1.000_023_68,
        -1.265_512_23,
    ];
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = C.iter().fold(0.0, |acc, c| acc * t + c);
    let r = t * (-z * z + poly).exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// Mean and standard error of channel `k` over the pixel means, treating
/// pixels as independent estimates of one value.
pub fn pixel_mean_se(s: &Snapshot, k: usize) -> (f64, f64) {
    let v: Vec<f64> = s.mean.data.iter().map(|p| p[k] as f64).collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// A z-test of `s`'s pixels against `expected`: |mean − expected| ≤ z·SE +
/// a tiny relative slack for single-precision arithmetic.
pub fn assert_z(label: &str, s: &Snapshot, expected: f64, z: f64) {
    let (mean, se) = pixel_mean_se(s, 0);
    let slack = 2e-5 * expected.abs().max(1e-3);
    let dev = (mean - expected).abs();
    assert!(
        dev <= z * se + slack,
        "{label}: mean {mean:.6} vs expected {expected:.6}: {:.2} standard errors (SE {se:.2e}, threshold z = {z:.2})",
        dev / se.max(1e-300)
    );
}

/// What a block of pixels says about one channel of an image.
#[derive(Clone, Copy, Debug)]
pub struct BlockStat {
    /// The mean of the block's pixel means.
    pub mean: f64,
    /// Its variance: the pixels' variances of the mean, summed, over n².
    pub var: f64,
    /// The effective number of samples behind the mean, (Σx)²/Σx²: near
    /// the sample count when every sample contributes alike, a handful when
    /// a few rare large samples (a small light found by BSDF sampling) make
    /// the whole sum — and then the mean is far from normal and the
    /// variance estimate says little.
    pub n_eff: f64,
}

/// Per block of `size`×`size` pixels (the last row and column of blocks may
/// be smaller), per channel.
pub fn block_stats(s: &Snapshot, size: usize) -> Vec<[BlockStat; 3]> {
    let (w, h) = (s.mean.width as usize, s.mean.height as usize);
    let spp = s.spp.max(1) as f64;
    let mut out = Vec::new();
    for by in (0..h).step_by(size) {
        for bx in (0..w).step_by(size) {
            let (mut m, mut v, mut s1, mut s2, mut n) =
                ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3], [0.0f64; 3], 0.0f64);
            for y in by..(by + size).min(h) {
                for x in bx..(bx + size).min(w) {
                    let i = y * w + x;
                    for k in 0..3 {
                        let (mk, vk) = (s.mean.data[i][k] as f64, s.variance.data[i][k] as f64);
                        m[k] += mk;
                        v[k] += vk;
                        // The pixel's Σx and Σx² back from its mean and the
                        // unbiased variance of that mean.
                        s1[k] += spp * mk;
                        s2[k] += spp * (spp - 1.0) * vk + spp * mk * mk;
                    }
                    n += 1.0;
                }
            }
            out.push([0, 1, 2].map(|k| BlockStat {
                mean: m[k] / n,
                var: v[k] / (n * n),
                n_eff: if s2[k] > 0.0 {
                    s1[k] * s1[k] / s2[k]
                } else {
                    0.0
                },
            }));
        }
    }
    out
}

/// A family of z-tests gathered before any is judged, so that the Šidák
/// threshold counts every test of the family, whatever their outcome.
#[derive(Default)]
pub struct Family {
    tests: Vec<(String, f64)>,
    skipped: usize,
}

/// The fewest effective samples behind a block mean for a z-test of it.
pub const MIN_N_EFF: f64 = 100.0;

impl Family {
    pub fn new() -> Self {
        Family::default()
    }

    /// One z-score.
    pub fn add(&mut self, label: String, z: f64) {
        self.tests.push((label, z));
    }

    /// Two renders of the same image, with independent samples: per block of
    /// `block` pixels and per channel, and over the whole image, the
    /// difference of the means in standard errors of that difference (both
    /// images' own variances). A relative floor of 1e-5 stands for single
    /// precision in regions of no variance.
    ///
    /// A block is tested only where both means rest on at least
    /// [`MIN_N_EFF`] effective samples: below that the normal approximation
    /// fails (and a block that found no light at all says nothing either).
    /// Those left out are counted in [`Family::skipped`]; blocks black in
    /// both images are neither.
    pub fn compare(&mut self, label: &str, a: &Snapshot, b: &Snapshot, block: usize) {
        assert_eq!(
            (a.mean.width, a.mean.height),
            (b.mean.width, b.mean.height),
            "{label}: images of different sizes"
        );
        let whole = a.mean.width.max(a.mean.height) as usize;
        let normal = |s: &BlockStat| s.n_eff >= MIN_N_EFF;
        let black = |s: &BlockStat| s.mean == 0.0 && s.var == 0.0;
        for (size, what) in [(block, "block"), (whole, "image")] {
            let (sa, sb) = (block_stats(a, size), block_stats(b, size));
            for (i, (ba, bb)) in sa.iter().zip(&sb).enumerate() {
                for k in 0..3 {
                    let (x, y) = (&ba[k], &bb[k]);
                    if black(x) && black(y) {
                        // A region no light reaches, in both.
                        continue;
                    }
                    if !(normal(x) && normal(y)) {
                        self.skipped += 1;
                        continue;
                    }
                    let floor = 1e-5 * x.mean.abs().max(y.mean.abs());
                    let se = (x.var + y.var + floor * floor).sqrt();
                    let d = x.mean - y.mean;
                    let z = if se > 0.0 { d / se } else { 0.0 };
                    self.add(
                        format!(
                            "{label}, {what} {i}, channel {k}: {:.6} vs {:.6}",
                            x.mean, y.mean
                        ),
                        z,
                    );
                }
            }
        }
    }

    /// Blocks left out of [`Family::compare`] for too few effective samples.
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// The number of tests so far.
    pub fn len(&self) -> usize {
        self.tests.len()
    }

    /// The largest |z| so far (NaN counts as infinite).
    pub fn worst(&self) -> f64 {
        self.tests
            .iter()
            .map(|(_, z)| if z.is_nan() { f64::INFINITY } else { z.abs() })
            .fold(0.0, f64::max)
    }

    /// The share of tests with |z| within the two-sided 99% bound (2.576),
    /// uncorrected: 0.99 is what independent unbiased estimates give.
    pub fn share_within_99(&self) -> f64 {
        let ok = self.tests.iter().filter(|(_, z)| z.abs() <= 2.576).count();
        ok as f64 / self.tests.len().max(1) as f64
    }

    /// Every |z| within the Šidák-corrected threshold at family-wise `alpha`;
    /// a failure lists the worst tests.
    pub fn assert_all(&self, alpha: f64) {
        let z = sidak_z(self.tests.len(), alpha);
        let mut bad: Vec<&(String, f64)> = self
            .tests
            .iter()
            .filter(|(_, v)| v.is_nan() || v.abs() > z)
            .collect();
        bad.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        assert!(
            bad.is_empty(),
            "{} of {} z-tests beyond the Šidák threshold {z:.2} (family-wise α = {alpha}); worst:\n{}",
            bad.len(),
            self.tests.len(),
            bad.iter()
                .take(12)
                .map(|(l, v)| format!("  z = {v:+.2}: {l}"))
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
}
