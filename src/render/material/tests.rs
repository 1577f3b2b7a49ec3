//! Every BSDF against itself and against closed forms: χ² goodness-of-fit of
//! `sample` against `pdf` (docs/testing.md), pdf normalization,
//! sample weight = eval/pdf, white-furnace energy bounds and the Fresnel
//! formulas' known values.

use super::*;
use crate::render::sampler::Pcg;
use crate::render::warp;
use crate::render::warp::chi2::{self, AxisBins};

/// Statistical tests in this file, for the Šidák correction at
/// family-wise α = 0.01.
const TESTS: f64 = 140.0;

fn alpha_per_test() -> f64 {
    1.0 - (1.0 - 0.01f64).powf(1.0 / TESTS)
}

/// The two-sided normal quantile for the per-test α (bisection on erfc
/// from the χ² machinery: P(|Z| > z) = P(χ²₁ > z²)).
fn z_per_test() -> f64 {
    let a = alpha_per_test();
    let (mut lo, mut hi) = (0.0f64, 20.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2::chi2_sf(mid * mid, 1.0) > a {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// A direction at polar angle `deg` from the normal (in the xz plane, a
/// little off it so φ = 0 is not special).
fn dir(deg: f32) -> Vec3 {
    let t = deg.to_radians();
    Vec3::new(t.sin() * 0.8, t.sin() * 0.6, t.cos()).normalize()
}

fn alpha_of(roughness: f32) -> f32 {
    (roughness * roughness).max(ALPHA_MIN)
}

fn conductor(roughness: f32) -> Bsdf {
    Bsdf::conductor(
        Fresnel::Schlick(Vec3::new(0.9, 0.6, 0.3)),
        alpha_of(roughness),
        false,
    )
}

fn principled(base: Vec3, metallic: f32, roughness: f32) -> Bsdf {
    Bsdf::principled(base, metallic, alpha_of(roughness), false)
}

const ROUGHNESS: [f32; 4] = [0.05, 0.3, 0.8, 1.0];
/// Incident angles (degrees from the normal), down to grazing.
const ANGLES: [f32; 4] = [0.0, 45.0, 75.0, 89.0];
const N: usize = 400_000;

/// χ² of `bsdf`'s samples for `wo` against its pdf, over bins around the
/// mirror direction with a spread matched to the lobe.
fn chi2_p(bsdf: &Bsdf, wo: Vec3, spread: f64) -> f64 {
    let mirror = Vec3::new(-wo.x, -wo.y, wo.z);
    let bins = AxisBins::new(mirror, spread, 32, 32);
    chi2::test_about(
        |u, ul| bsdf.sample(wo, u, ul).map(|s| s.wi),
        |wi| bsdf.pdf(wo, wi),
        N,
        &bins,
    )
}

fn lobe_spread(roughness: f32) -> f64 {
    (2.0 * alpha_of(roughness) as f64).min(1.0)
}

#[test]
fn chi2_conductor_visible_normal_sampling() {
    for r in ROUGHNESS {
        for deg in ANGLES {
            let p = chi2_p(&conductor(r), dir(deg), lobe_spread(r));
            assert!(p > alpha_per_test(), "roughness {r}, {deg}°: p = {p}");
        }
    }
}

#[test]
fn chi2_principled_mixture() {
    // Both lobes matter: binned finely around the specular peak, and
    // coarsely (θ′ uniform) for the diffuse base.
    let base = Vec3::new(0.9, 0.5, 0.2);
    for r in ROUGHNESS {
        for deg in ANGLES {
            let m = principled(base, 0.3, r);
            // (The coarse bins cannot integrate a lobe narrower than their
            // 0.01 rad quadrature steps; for the widest lobes they are the
            // lobe's own bins.)
            let spreads: &[f64] = if (0.1..1.0).contains(&lobe_spread(r)) {
                &[lobe_spread(r), 1.0]
            } else {
                &[lobe_spread(r)]
            };
            for &spread in spreads {
                let p = chi2_p(&m, dir(deg), spread);
                assert!(
                    p > alpha_per_test(),
                    "roughness {r}, {deg}°, spread {spread}: p = {p}"
                );
            }
        }
    }
    for metallic in [0.0, 1.0] {
        let m = principled(base, metallic, 0.3);
        let p = chi2_p(&m, dir(45.0), lobe_spread(0.3));
        assert!(p > alpha_per_test(), "metallic {metallic}: p = {p}");
    }
}

#[test]
fn chi2_two_sided_reflectors_from_behind() {
    for m in [
        Bsdf::conductor(Fresnel::Schlick(Vec3::ONE), 0.09, true),
        Bsdf::principled(Vec3::splat(0.7), 0.2, 0.09, true),
    ] {
        let b = m;
        let wo = -dir(40.0);
        let p = chi2_p(&b, wo, 0.18);
        assert!(p > alpha_per_test(), "{m:?}: p = {p}");
        // Every sample stays on wo's side.
        let mut rng = Pcg::new(3);
        for _ in 0..1000 {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            if let Some(s) = b.sample(wo, u, rng.next_f32()) {
                assert!(s.wi.z < 0.0);
            }
        }
        // One-sided, the back is black.
        let one = match m {
            Bsdf::Conductor(c) => Bsdf::Conductor(Conductor {
                two_sided: false,
                ..c
            }),
            Bsdf::Principled(p) => Bsdf::Principled(Principled {
                two_sided: false,
                ..p
            }),
            _ => unreachable!(),
        };
        assert!(one.sample(wo, Vec2::splat(0.3), 0.5).is_none());
        assert_eq!(one.eval(wo, -Vec3::Z), Vec3::ZERO);
        assert_eq!(one.pdf(wo, -Vec3::Z), 0.0);
    }
}

#[test]
fn chi2_detects_a_wrong_pdf() {
    // The test has power: GGX samples of α = 0.09 against the pdf of
    // α = 0.099 (10% off), and against a pdf missing the masking G1(wo).
    let b = conductor(0.3);
    let wrong = conductor(0.3 * 1.1f32.sqrt());
    for deg in [0.0, 60.0] {
        let wo = dir(deg);
        let bins = AxisBins::new(Vec3::new(-wo.x, -wo.y, wo.z), 0.18, 32, 32);
        let p = chi2::test_about(
            |u, ul| b.sample(wo, u, ul).map(|s| s.wi),
            |wi| wrong.pdf(wo, wi),
            N,
            &bins,
        );
        assert!(p < 1e-6, "wrong α at {deg}°: p = {p}");
    }
    let (b, wo) = (conductor(0.8), dir(80.0));
    let a = alpha_of(0.8);
    let bins = AxisBins::new(Vec3::new(-wo.x, -wo.y, wo.z), 1.0, 32, 32);
    let p = chi2::test_about(
        |u, ul| b.sample(wo, u, ul).map(|s| s.wi),
        |wi| ggx::half(wo, wi).map_or(0.0, |h| ggx::d(a, h) / (4.0 * wo.z)),
        N,
        &bins,
    );
    assert!(p < 1e-6, "missing G1: p = {p}");
}

/// Every non-delta BSDF of the tests, with a label.
fn rough_bsdfs() -> Vec<(String, Bsdf)> {
    let mut out = Vec::new();
    for r in ROUGHNESS {
        out.push((format!("conductor {r}"), conductor(r)));
        for m in [0.0, 0.3, 1.0] {
            out.push((
                format!("principled {r} metallic {m}"),
                principled(Vec3::new(0.9, 0.5, 0.2), m, r),
            ));
        }
    }
    out
}

#[test]
fn sample_weight_is_eval_over_pdf() {
    let mut rng = Pcg::new(11);
    for (label, b) in rough_bsdfs() {
        for deg in ANGLES {
            let wo = dir(deg);
            for _ in 0..2000 {
                let u = Vec2::new(rng.next_f32(), rng.next_f32());
                let Some(s) = b.sample(wo, u, rng.next_f32()) else {
                    continue;
                };
                assert!(!s.delta && s.pdf > 0.0 && s.weight.is_finite());
                let pdf = b.pdf(wo, s.wi);
                // pdf(wo, wi) rebuilds h = (wo + wi)/|wo + wi|: its x and y
                // carry an absolute f32 error of ~ε/(wo·h), which a lobe of
                // width α feels relatively as ε/((wo·h)·α).
                let (h, a) = match b {
                    Bsdf::Conductor(Conductor { alpha, .. })
                    | Bsdf::Principled(Principled { alpha, .. }) => {
                        ((wo + s.wi).normalize(), alpha)
                    }
                    _ => unreachable!(),
                };
                let tol = 1e-4 + 4.0 * f32::EPSILON / (wo.dot(h) * a);
                assert!(
                    (pdf - s.pdf).abs() <= tol * pdf,
                    "{label} {deg}°: pdf {pdf} vs sample's {}",
                    s.pdf
                );
                let w = b.eval(wo, s.wi) / pdf;
                assert!(
                    (w - s.weight).abs().max_element() <= tol * w.max_element().max(1e-3),
                    "{label} {deg}°: eval/pdf {w} vs weight {}",
                    s.weight
                );
            }
            // Where f > 0 the pdf is too (no light the sampler can't find).
            for i in 0..64 {
                for j in 0..64 {
                    let wi = warp::uniform_hemisphere(Vec2::new(
                        (i as f32 + 0.5) / 64.0,
                        (j as f32 + 0.5) / 64.0,
                    ));
                    if b.eval(wo, wi) != Vec3::ZERO {
                        assert!(b.pdf(wo, wi) > 0.0, "{label} {deg}°: {wi}");
                    }
                }
            }
        }
    }
}

#[test]
fn pdf_integrates_to_the_fraction_of_samples_kept() {
    // ∫ pdf over the sphere ≤ 1; it is less than 1 by the probability that
    // a sampled microfacet reflects below the horizon (a dropped sample),
    // which a binomial z-test compares.
    let z = z_per_test();
    for (label, b) in rough_bsdfs().into_iter().step_by(2) {
        for deg in [0.0, 75.0] {
            let wo = dir(deg);
            let r = match b {
                Bsdf::Conductor(Conductor { alpha, .. })
                | Bsdf::Principled(Principled { alpha, .. }) => alpha as f64,
                _ => unreachable!(),
            };
            let bins = AxisBins::new(Vec3::new(-wo.x, -wo.y, wo.z), (2.0 * r).min(1.0), 48, 48);
            let integral: f64 = bins.integrate(&|wi| b.pdf(wo, wi), 24).iter().sum();
            let n = 200_000;
            let mut rng = Pcg::new(5);
            let kept = (0..n)
                .filter(|_| {
                    let u = Vec2::new(rng.next_f32(), rng.next_f32());
                    b.sample(wo, u, rng.next_f32()).is_some()
                })
                .count() as f64
                / n as f64;
            let se = (kept * (1.0 - kept) / n as f64).sqrt();
            assert!(integral <= 1.0 + 1e-3, "{label} {deg}°: ∫pdf = {integral}");
            assert!(
                (integral - kept).abs() <= z * se + 1e-3,
                "{label} {deg}°: ∫pdf = {integral}, kept {kept} ± {se}"
            );
        }
    }
}

#[test]
fn ggx_distribution_is_normalized() {
    // ∫ D(h) cos θh dωh = 1 over the hemisphere.
    for r in ROUGHNESS {
        let a = alpha_of(r);
        let bins = AxisBins::new(Vec3::Z, (2.0 * a as f64).min(1.0), 48, 8);
        let i: f64 = bins
            .integrate(&|h| if h.z > 0.0 { ggx::d(a, h) * h.z } else { 0.0 }, 32)
            .iter()
            .sum();
        assert!((i - 1.0).abs() < 1e-3, "roughness {r}: {i}");
    }
}

/// Mean and standard error of the sampled albedo ∫ f cos dω for `wo`.
fn albedo(b: &Bsdf, wo: Vec3, n: usize, seed: u64) -> (f64, f64) {
    let mut rng = Pcg::new(seed);
    let (mut s, mut s2) = (0.0f64, 0.0f64);
    for _ in 0..n {
        let u = Vec2::new(rng.next_f32(), rng.next_f32());
        let w = b
            .sample(wo, u, rng.next_f32())
            .map_or(0.0, |s| s.weight.max_element() as f64);
        s += w;
        s2 += w * w;
    }
    let mean = s / n as f64;
    let var = (s2 / n as f64 - mean * mean).max(0.0);
    (mean, (var / n as f64).sqrt())
}

#[test]
fn white_furnace_reflects_at_most_everything() {
    // Albedo-1 materials: ∫ f cos dω ≤ 1, one-sided z-test on the estimate.
    let z = z_per_test();
    let mut cases: Vec<(String, Bsdf)> = Vec::new();
    for r in ROUGHNESS {
        cases.push((
            format!("conductor F=1 {r}"),
            Bsdf::conductor(Fresnel::Schlick(Vec3::ONE), alpha_of(r), false),
        ));
        for m in [0.0, 0.5, 1.0] {
            cases.push((
                format!("principled white {r} metallic {m}"),
                principled(Vec3::ONE, m, r),
            ));
        }
    }
    for (label, b) in cases {
        for deg in [0.0, 60.0, 85.0, 89.9] {
            let (mean, se) = albedo(&b, dir(deg), 100_000, 17);
            assert!(mean <= 1.0 + z * se + 1e-6, "{label} {deg}°: {mean} ± {se}");
        }
    }
    // Lambertian albedo 1 and a smooth F = 1 mirror: every sample carries 1.
    let mut rng = Pcg::new(2);
    for b in [
        Bsdf::lambert(Vec3::ONE),
        Bsdf::conductor(Fresnel::Schlick(Vec3::ONE), 0.0, false),
    ] {
        for deg in [0.0, 30.0, 60.0, 89.0, 89.99] {
            for _ in 0..100 {
                let u = Vec2::new(rng.next_f32(), rng.next_f32());
                if let Some(s) = b.sample(dir(deg), u, rng.next_f32()) {
                    assert_eq!(s.weight, Vec3::ONE, "{b:?} {deg}°");
                }
            }
        }
    }
}

#[test]
fn smooth_mirror_reflects_about_the_normal() {
    for (fresnel, two_sided) in [
        (Fresnel::Schlick(Vec3::splat(0.5)), false),
        (
            Fresnel::Complex {
                eta: Vec3::new(0.2, 0.4, 1.4),
                k: Vec3::new(3.4, 2.3, 1.8),
            },
            true,
        ),
    ] {
        let b = Bsdf::conductor(fresnel, 0.0, two_sided);
        assert!(b.is_delta());
        for deg in [0.0, 40.0, 89.0] {
            let wo = dir(deg);
            let s = b.sample(wo, Vec2::splat(0.3), 0.7).unwrap();
            assert!(s.delta);
            assert!((s.wi - Vec3::new(-wo.x, -wo.y, wo.z)).length() < 1e-6);
            assert!((s.weight - fresnel.eval(wo.z)).abs().max_element() < 1e-6);
            // Delta lobes have no density for other strategies to find.
            assert_eq!(b.eval(wo, s.wi), Vec3::ZERO);
            assert_eq!(b.pdf(wo, s.wi), 0.0);
            if two_sided {
                let s = b.sample(flip_z(wo), Vec2::splat(0.3), 0.7).unwrap();
                assert!((s.wi - Vec3::new(-wo.x, -wo.y, -wo.z)).length() < 1e-6);
            }
        }
    }
}

#[test]
fn dielectric_conserves_energy_and_obeys_snell() {
    // Per sample: a reflection carries exactly 1 and a refraction exactly
    // (η_o/η_i)², so R + T = 1 with the radiance scaling undone; the
    // directions obey the law of reflection and Snell's law.
    for eta in [1.5f32, 1.0 / 1.33, 2.4] {
        let b = Bsdf::dielectric(eta);
        assert!(b.is_delta() && !b.one_sided());
        for deg in [0.0, 20.0, 45.0, 70.0, 89.0] {
            for side in [1.0f32, -1.0] {
                let wo = Vec3::new(dir(deg).x, dir(deg).y, side * dir(deg).z);
                let f = fresnel_dielectric(wo.z, eta);
                assert!((0.0..=1.0).contains(&f));
                let (eta_o, eta_i) = if side > 0.0 { (1.0, eta) } else { (eta, 1.0) };
                for k in 0..64 {
                    let s = b.sample(wo, Vec2::ZERO, (k as f32 + 0.5) / 64.0).unwrap();
                    assert!(s.delta && (s.wi.length() - 1.0).abs() < 1e-5);
                    if s.wi.z * wo.z > 0.0 {
                        assert_eq!(s.weight, Vec3::ONE);
                        assert_eq!(s.pdf, f);
                        assert!((s.wi - Vec3::new(-wo.x, -wo.y, wo.z)).length() < 1e-6);
                    } else {
                        let unscaled = s.weight * (eta_i / eta_o) * (eta_i / eta_o);
                        assert!((unscaled - Vec3::ONE).abs().max_element() < 1e-6);
                        assert!((s.pdf - (1.0 - f)).abs() < 1e-6);
                        // Snell: η_o sin θo = η_i sin θi, in the plane of incidence.
                        let (so, si) = (wo.truncate().length(), s.wi.truncate().length());
                        assert!(
                            (eta_o * so - eta_i * si).abs() < 1e-5,
                            "{eta} {deg}° {side}"
                        );
                        assert!(wo.truncate().dot(s.wi.truncate()) <= 0.0);
                    }
                }
            }
        }
    }
}

#[test]
fn dielectric_chooses_reflection_with_probability_fresnel() {
    // The discrete choice: the count of reflections out of n is binomial
    // (n, F); z-tested.
    let z = z_per_test();
    let eta = 1.5f32;
    let b = Bsdf::dielectric(eta);
    let mut rng = Pcg::new(9);
    let n = 100_000;
    for (deg, side) in [
        (0.0, 1.0),
        (60.0, 1.0),
        (85.0, 1.0),
        (89.5, 1.0),
        (0.0, -1.0),
        (30.0, -1.0),
        (41.0, -1.0),
        (60.0, -1.0), // past the critical angle: always reflects
    ] {
        let d = dir(deg);
        let wo = Vec3::new(d.x, d.y, side * d.z);
        let f = fresnel_dielectric(wo.z, eta) as f64;
        let reflected = (0..n)
            .filter(|_| {
                let s = b.sample(wo, Vec2::ZERO, rng.next_f32()).unwrap();
                s.wi.z * wo.z > 0.0
            })
            .count() as f64;
        let se = (n as f64 * f * (1.0 - f)).sqrt();
        if f >= 1.0 {
            assert_eq!(reflected, n as f64, "total internal reflection at {deg}°");
        } else {
            assert!(
                (reflected - n as f64 * f).abs() <= z * se + 1e-9,
                "{deg}° side {side}: {reflected} reflections, expected {} ± {se}",
                n as f64 * f
            );
        }
    }
}

#[test]
fn fresnel_known_values() {
    // Dielectric: ((η−1)/(η+1))² at normal incidence, 1 at grazing, total
    // internal reflection past the critical angle, and the same value for
    // the two directions of one refraction (reciprocity).
    let eta = 1.5f32;
    assert!((fresnel_dielectric(1.0, eta) - 0.04).abs() < 1e-6);
    assert!((fresnel_dielectric(-1.0, eta) - 0.04).abs() < 1e-6);
    assert!((fresnel_dielectric(1e-6, eta) - 1.0).abs() < 1e-4);
    let crit = (1.0 / eta).asin();
    assert_eq!(fresnel_dielectric(-(crit + 0.01).cos(), eta), 1.0);
    assert!(fresnel_dielectric(-(crit - 0.01).cos(), eta) < 1.0);
    for deg in [10.0f32, 35.0, 60.0, 80.0] {
        let ci = deg.to_radians().cos();
        let st = deg.to_radians().sin() / eta;
        let ct = (1.0 - st * st).sqrt();
        let (a, b) = (fresnel_dielectric(ci, eta), fresnel_dielectric(-ct, eta));
        assert!((a - b).abs() < 1e-5, "{deg}°: {a} vs {b}");
    }
    // Brewster's angle: the parallel polarization vanishes, F = r_perp²/2.
    let tb = eta.atan();
    let (ci, ct) = (tb.cos(), (tb.sin() / eta).asin().cos());
    let r_perp = (ci - eta * ct) / (ci + eta * ct);
    assert!((fresnel_dielectric(ci, eta) - 0.5 * r_perp * r_perp).abs() < 1e-6);

    // Conductor: the closed form at normal incidence, 1 at grazing, and the
    // dielectric value when k = 0.
    for (e, k) in [(0.18f32, 3.42f32), (1.35, 7.47), (0.27, 3.6)] {
        let r0 = ((e - 1.0).powi(2) + k * k) / ((e + 1.0).powi(2) + k * k);
        assert!((fresnel_conductor(1.0, e, k) - r0).abs() < 1e-6);
        assert!((fresnel_conductor(0.0, e, k) - 1.0).abs() < 1e-6);
        for c in [0.1f32, 0.5, 0.9] {
            let f = fresnel_conductor(c, e, k);
            assert!(f.is_finite() && (0.0..=1.0).contains(&f));
        }
    }
    for c in [0.05f32, 0.3, 0.7, 1.0] {
        let (a, b) = (fresnel_conductor(c, 1.5, 0.0), fresnel_dielectric(c, 1.5));
        assert!((a - b).abs() < 1e-5, "cos {c}: {a} vs {b}");
    }
    // Schlick: f0 at normal incidence, 1 at grazing.
    let f0 = Vec3::new(0.04, 0.5, 1.0);
    assert!((schlick(f0, 1.0) - f0).abs().max_element() < 1e-7);
    assert!((schlick(f0, 0.0) - Vec3::ONE).abs().max_element() < 1e-7);
}

#[test]
fn grazing_and_degenerate_directions_stay_finite() {
    let mut bsdfs: Vec<Bsdf> = rough_bsdfs().into_iter().map(|(_, b)| b).collect();
    bsdfs.push(Bsdf::dielectric(1.5));
    bsdfs.push(Bsdf::conductor(
        Fresnel::Complex {
            eta: Vec3::splat(0.2),
            k: Vec3::splat(3.0),
        },
        0.0,
        true,
    ));
    let dirs = [
        Vec3::Z,
        -Vec3::Z,
        Vec3::X,
        Vec3::new(1.0, 0.0, 1e-8).normalize(),
        Vec3::new(1.0, 0.0, -1e-8).normalize(),
        dir(89.999),
        dir(0.001),
    ];
    for b in &bsdfs {
        for &wo in &dirs {
            for &wi in &dirs {
                let (f, p) = (b.eval(wo, wi), b.pdf(wo, wi));
                assert!(
                    f.is_finite() && p.is_finite() && p >= 0.0,
                    "{b:?} {wo} {wi}"
                );
            }
            for u in [0.0f32, 0.5, 0.999_999_9] {
                if let Some(s) = b.sample(wo, Vec2::new(u, 1.0 - u), u) {
                    assert!(
                        s.weight.is_finite() && s.wi.is_finite() && s.pdf >= 0.0,
                        "{b:?} {wo}: {s:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn diffuse_sample_eval_pdf_agree() {
    let m = Bsdf::lambert(Vec3::splat(0.5));
    let wo = Vec3::new(0.3, 0.1, 0.9).normalize();
    let mut rng = Pcg::new(1);
    for _ in 0..1000 {
        let u = Vec2::new(rng.next_f32(), rng.next_f32());
        if let Some(s) = m.sample(wo, u, 0.0) {
            let pdf = m.pdf(wo, s.wi);
            assert!((pdf - s.pdf).abs() <= 1e-5 * pdf.max(1.0));
            let w = m.eval(wo, s.wi) / pdf;
            assert!((w - s.weight).abs().max_element() < 1e-4);
        }
    }
    // Behind the surface: black.
    assert_eq!(m.eval(-wo, wo), Vec3::ZERO);
    assert!(m.sample(-wo, Vec2::splat(0.5), 0.0).is_none());
}

#[test]
fn diffuse_pdf_integrates_to_one() {
    let m = Bsdf::lambert(Vec3::ONE);
    let wo = Vec3::Z;
    let n = 400;
    let mut sum = 0.0f64;
    for i in 0..n {
        for j in 0..n {
            let w = warp::uniform_sphere(Vec2::new(
                (i as f32 + 0.5) / n as f32,
                (j as f32 + 0.5) / n as f32,
            ));
            sum += m.pdf(wo, w) as f64;
        }
    }
    let integral = sum * 4.0 * std::f64::consts::PI / (n * n) as f64;
    assert!((integral - 1.0).abs() < 1e-3, "{integral}");
}
