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
