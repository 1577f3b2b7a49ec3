//! Warps from the unit square to the domains the estimators sample, each with
//! its pdf (in the measure named by the function).

use crate::render::simd::scalar::F1;
use glam::{Vec2, Vec3};
use std::f32::consts::{FRAC_1_PI, PI};

pub const INV_2PI: f32 = 0.5 * FRAC_1_PI;
pub const INV_4PI: f32 = 0.25 * FRAC_1_PI;

/// Uniform direction on the hemisphere z ≥ 0; pdf 1/(2π) per steradian.
#[inline]
pub fn uniform_hemisphere(u: Vec2) -> Vec3 {
    let z = u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Uniform direction on the unit sphere; pdf 1/(4π).
#[inline]
pub fn uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Concentric (Shirley–Chiu) map to the unit disk; pdf 1/π per unit area.
#[inline]
pub fn concentric_disk(u: Vec2) -> Vec2 {
    let (x, y) = lanes::concentric_disk(F1(u.x), F1(u.y));
    Vec2::new(x.0, y.0)
}

/// Cosine-weighted direction on the hemisphere z ≥ 0 (Malley's method);
/// pdf cos θ / π.
#[inline]
pub fn cosine_hemisphere(u: Vec2) -> Vec3 {
    let d = lanes::cosine_hemisphere(F1(u.x), F1(u.y));
    Vec3::new(d.x.0, d.y.0, d.z.0)
}

#[inline]
pub fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    cos_theta.max(0.0) * FRAC_1_PI
}

/// Uniform barycentrics (b1, b2) on a triangle; pdf 1/area.
#[inline]
pub fn uniform_triangle(u: Vec2) -> Vec2 {
    let (b1, b2) = lanes::uniform_triangle(F1(u.x), F1(u.y));
    Vec2::new(b1.0, b2.0)
}

/// Direction in a cone of half-angle θmax around +z, uniform in solid
/// angle: pdf 1/(2π(1 − cos θmax)). `one_minus_cos_max` is passed instead of
/// cos θmax so that tiny cones keep their precision.
#[inline]
pub fn uniform_cone(u: Vec2, one_minus_cos_max: f32) -> Vec3 {
    // 1 - cos θ = u·(1 - cos θmax), kept in that form against cancellation.
    let one_minus_cos = u.x * one_minus_cos_max;
    let cos_theta = 1.0 - one_minus_cos;
    let sin_theta = (one_minus_cos * (2.0 - one_minus_cos)).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(sin_theta * phi.cos(), sin_theta * phi.sin(), cos_theta)
}

#[inline]
pub fn uniform_cone_pdf(one_minus_cos_max: f32) -> f32 {
    1.0 / (2.0 * PI * one_minus_cos_max)
}

/// Power heuristic (β = 2) weight of a sample drawn with pdf `a` against a
/// competing strategy with pdf `b`.
#[inline]
pub fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2.is_infinite() {
        return 1.0;
    }
    if a2 + b2 == 0.0 {
        0.0
    } else {
        a2 / (a2 + b2)
    }
}

/// The warps the packet path tracer uses, written for lanes ([`Float`](super::simd::Float)) and
/// used one lane at a time by the scalar functions above, so that both give
/// the same directions for the same random numbers, bit for bit. Branches
/// are selects: a lane's choice is a mask, not a jump.
pub mod lanes {
    use crate::render::simd::{Float, V3};
    use std::f32::consts::FRAC_PI_4;

    /// sin and cos of |x| ≤ π/4, by the minimax polynomials of the Cephes
    /// library's sinf and cosf (errors of an ulp or so).
    #[inline(always)]
    pub fn sincos_quarter<F: Float>(x: F) -> (F, F) {
        let s = F::splat;
        let z = x * x;
        let sin = ((s(-1.951_529_6e-4) * z + s(8.332_161e-3)) * z - s(1.666_665_5e-1)) * z * x + x;
        let cos = ((s(2.443_315_7e-5) * z - s(1.388_731_6e-3)) * z + s(4.166_664_6e-2)) * z * z
            - s(0.5) * z
            + s(1.0);
        (sin, cos)
    }

    /// Concentric (Shirley–Chiu) map of (u, v) to the unit disk.
    #[inline(always)]
    pub fn concentric_disk<F: Float>(u: F, v: F) -> (F, F) {
        let one = F::splat(1.0);
        let (ox, oy) = (F::splat(2.0) * u - one, F::splat(2.0) * v - one);
        // Wedges around x (|ox| > |oy|): r = ox, θ = π/4·oy/ox; around y:
        // r = oy, θ = π/2 − π/4·ox/oy, whose sin and cos are the cos and sin
        // of π/4·ox/oy.
        let around_x = ox.abs().gt(oy.abs());
        let r = F::select(around_x, ox, oy);
        let a = F::select(around_x, oy, ox);
        let centre = ox.eq(F::zero()) & oy.eq(F::zero());
        let phi = F::splat(FRAC_PI_4) * (a / F::select(centre, one, r));
        let (s, c) = sincos_quarter(phi);
        let x = r * F::select(around_x, c, s);
        let y = r * F::select(around_x, s, c);
        (
            F::select(centre, F::zero(), x),
            F::select(centre, F::zero(), y),
        )
    }

    /// Cosine-weighted direction on the hemisphere z ≥ 0 (Malley's method).
    #[inline(always)]
    pub fn cosine_hemisphere<F: Float>(u: F, v: F) -> V3<F> {
        let (x, y) = concentric_disk(u, v);
        let z = (F::splat(1.0) - (x * x + y * y)).max(F::zero()).sqrt();
        V3::new(x, y, z)
    }

    /// Uniform barycentrics (b1, b2) on a triangle by Heitz's low-distortion
    /// map, which keeps the stratification of the square.
    #[inline(always)]
    pub fn uniform_triangle<F: Float>(u: F, v: F) -> (F, F) {
        let half = F::splat(0.5);
        let first = u.lt(v);
        let b0 = F::select(first, u * half, u - v * half);
        let b1 = F::select(first, v - u * half, v * half);
        (b1, F::splat(1.0) - b0 - b1)
    }
}

#[cfg(test)]
pub(crate) mod chi2 {
    //! A χ² goodness-of-fit test of direction samplers against their pdfs,
    //! over bins of equal solid angle (cos θ × φ), as pbrt's and Mitsuba's
    //! tests do. Expected counts come from integrating the pdf per bin
    //! numerically; bins expecting fewer than 5 samples are pooled.
    use super::*;

    /// Upper tail of the χ² distribution, by the regularized gamma function.
    pub fn chi2_sf(x: f64, dof: f64) -> f64 {
        1.0 - lower_gamma_regularized(dof / 2.0, x / 2.0)
    }

    fn lower_gamma_regularized(a: f64, x: f64) -> f64 {
        if x <= 0.0 {
            return 0.0;
        }
        let ln_gamma_a = ln_gamma(a);
        if x < a + 1.0 {
            let (mut sum, mut term, mut n) = (1.0 / a, 1.0 / a, a);
            for _ in 0..10_000 {
                n += 1.0;
                term *= x / n;
                sum += term;
                if term.abs() < sum.abs() * 1e-15 {
                    break;
                }
            }
            sum * (-x + a * x.ln() - ln_gamma_a).exp()
        } else {
            // Continued fraction for the upper tail (Lentz).
            let (mut b, mut c, mut d) = (x + 1.0 - a, 1e300, 1.0 / (x + 1.0 - a));
            let mut h = d;
            for i in 1..10_000 {
                let an = -(i as f64) * (i as f64 - a);
                b += 2.0;
                d = an * d + b;
                if d.abs() < 1e-300 {
                    d = 1e-300;
                }
                c = b + an / c;
                if c.abs() < 1e-300 {
                    c = 1e-300;
                }
                d = 1.0 / d;
                let del = d * c;
                h *= del;
                if (del - 1.0).abs() < 1e-15 {
                    break;
                }
            }
            1.0 - (-x + a * x.ln() - ln_gamma_a).exp() * h
        }
    }

    fn ln_gamma(x: f64) -> f64 {
        // Lanczos approximation (g = 7, n = 9).
        const C: [f64; 9] = [
            0.999_999_999_999_809_9,
            676.520_368_121_885_1,
            -1_259.139_216_722_402_8,
            771.323_428_777_653_1,
            -176.615_029_162_140_6,
            12.507_343_278_686_905,
            -0.138_571_095_265_720_12,
            9.984_369_578_019_572e-6,
            1.505_632_735_149_311_6e-7,
        ];
        if x < 0.5 {
            (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x)
        } else {
            let x = x - 1.0;
            let mut a = C[0];
            let t = x + 7.5;
            for (i, c) in C.iter().enumerate().skip(1) {
                a += c / (x + i as f64);
            }
            0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
        }
    }

    /// Runs the test: `sample` maps a uniform 2D point to a unit direction
    /// (or None), `pdf` gives its solid-angle density. Returns the p-value.
    pub fn test_directions(
        mut sample: impl FnMut(Vec2) -> Option<Vec3>,
        pdf: impl Fn(Vec3) -> f32,
        n_samples: usize,
    ) -> f64 {
        const THETA: usize = 10;
        const PHI: usize = 20;
        let mut observed = vec![0.0f64; THETA * PHI];
        let mut rng = crate::render::sampler::Pcg::new(0x5eed);
        let bin = |w: Vec3| {
            let ct = ((w.z + 1.0) * 0.5 * THETA as f32)
                .floor()
                .clamp(0.0, THETA as f32 - 1.0);
            let mut phi = w.y.atan2(w.x);
            if phi < 0.0 {
                phi += 2.0 * PI;
            }
            let p = (phi / (2.0 * PI) * PHI as f32)
                .floor()
                .clamp(0.0, PHI as f32 - 1.0);
            ct as usize * PHI + p as usize
        };
        for _ in 0..n_samples {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            if let Some(w) = sample(u) {
                assert!(
                    (w.length() - 1.0).abs() < 1e-3,
                    "sample not normalized: {w:?}"
                );
                observed[bin(w)] += 1.0;
            }
        }
        // Expected counts: integrate the pdf over each (cos θ, φ) bin with a
        // fine midpoint rule (dω = d cos θ dφ).
        let mut expected = vec![0.0f64; THETA * PHI];
        const SUB: usize = 24;
        for (b, e) in expected.iter_mut().enumerate() {
            let (ti, pi) = (b / PHI, b % PHI);
            let mut sum = 0.0f64;
            for i in 0..SUB {
                for j in 0..SUB {
                    let z = -1.0 + 2.0 * (ti as f64 + (i as f64 + 0.5) / SUB as f64) / THETA as f64;
                    let phi =
                        2.0 * std::f64::consts::PI * (pi as f64 + (j as f64 + 0.5) / SUB as f64)
                            / PHI as f64;
                    let r = (1.0 - z * z).max(0.0).sqrt();
                    let w = Vec3::new((r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32);
                    sum += pdf(w) as f64;
                }
            }
            let cell = (2.0 / THETA as f64) * (2.0 * std::f64::consts::PI / PHI as f64);
            *e = sum / (SUB * SUB) as f64 * cell * n_samples as f64;
        }
        pooled_p_value(&observed, &expected)
    }

    /// The p-value of observed against expected counts: cells expecting
    /// fewer than 5 samples are pooled, then Σ (o − e)²/e is referred to χ².
    /// Samples in a cell where nothing is expected fail the test outright.
    pub fn pooled_p_value(observed: &[f64], expected: &[f64]) -> f64 {
        let mut order: Vec<usize> = (0..expected.len()).collect();
        order.sort_by(|&a, &b| expected[a].partial_cmp(&expected[b]).unwrap());
        // (observed, expected) of the cells tested, smallest first; the pool
        // collects cells until it expects 5 samples.
        let mut cells: Vec<(f64, f64)> = Vec::new();
        let (mut pool_o, mut pool_e) = (0.0, 0.0);
        for &i in &order {
            if expected[i] < 5.0 || pool_e > 0.0 && pool_e < 5.0 {
                // Also cells where the quadrature found no pdf (or that the
                // pdf's edge cuts): their samples count against the pool.
                pool_o += observed[i];
                pool_e += expected[i];
                continue;
            }
            cells.push((observed[i], expected[i]));
        }
        if pool_e >= 5.0 {
            cells.push((pool_o, pool_e));
        } else if let Some(first) = cells.first_mut() {
            first.0 += pool_o;
            first.1 += pool_e;
        } else if pool_e > 0.0 {
            cells.push((pool_o, pool_e));
        } else if pool_o > 0.0 {
            return 0.0; // samples where the pdf is zero everywhere
        }
        let chi2: f64 = cells.iter().map(|(o, e)| (o - e).powi(2) / e).sum();
        chi2_sf(chi2, (cells.len().max(2) - 1) as f64)
    }

    /// The bins of [`test_about`]: polar angle θ′ from `axis` warped by
    /// θ′ = 2·atan(s·tan(πt/2)), t ∈ [0, 1] in equal steps, so that half of
    /// the θ′ bins lie within about 2s of the axis and a lobe of width ≈ s
    /// spreads over many bins; φ′ in equal steps around the axis.
    pub struct AxisBins {
        pub frame: crate::render::geometry::Frame,
        pub spread: f64,
        pub theta: usize,
        pub phi: usize,
    }

    impl AxisBins {
        pub fn new(axis: Vec3, spread: f64, theta: usize, phi: usize) -> Self {
            AxisBins {
                frame: crate::render::geometry::Frame::new(axis.normalize()),
                spread,
                theta,
                phi,
            }
        }
        fn theta_of(&self, t: f64) -> f64 {
            2.0 * (self.spread * (std::f64::consts::FRAC_PI_2 * t).tan()).atan()
        }
        fn t_of(&self, theta: f64) -> f64 {
            std::f64::consts::FRAC_2_PI * ((0.5 * theta).tan() / self.spread).atan()
        }
        pub fn bin(&self, w: Vec3) -> usize {
            let l = self.frame.to_local(w).as_dvec3();
            let theta = (l.x.hypot(l.y)).atan2(l.z);
            let mut phi = l.y.atan2(l.x);
            if phi < 0.0 {
                phi += 2.0 * std::f64::consts::PI;
            }
            let ti = ((self.t_of(theta) * self.theta as f64) as usize).min(self.theta - 1);
            let pi =
                ((phi / (2.0 * std::f64::consts::PI) * self.phi as f64) as usize).min(self.phi - 1);
            ti * self.phi + pi
        }
        /// ∫ pdf over each bin: the midpoint rule on sub-cells whose solid
        /// angles are exact, `sub` per bin in φ′ and at least `sub` (and at
        /// most 0.01 rad wide) in θ′, so wide bins far from the axis are
        /// integrated as finely as the lobe near it.
        pub fn integrate(&self, pdf: &impl Fn(Vec3) -> f32, sub: usize) -> Vec<f64> {
            use std::f64::consts::PI;
            let mut out = vec![0.0f64; self.theta * self.phi];
            let dphi = 2.0 * PI / (self.phi * sub) as f64;
            for ti in 0..self.theta {
                let lo = self.theta_of(ti as f64 / self.theta as f64);
                let hi = self.theta_of((ti + 1) as f64 / self.theta as f64);
                let n = sub.max(((hi - lo) / 0.01).ceil() as usize);
                for i in 0..n {
                    let a = lo + (hi - lo) * i as f64 / n as f64;
                    let b = lo + (hi - lo) * (i + 1) as f64 / n as f64;
                    let tm = 0.5 * (a + b);
                    // cos a − cos b without cancellation.
                    let band = 2.0 * tm.sin() * (0.5 * (b - a)).sin() * dphi;
                    let (st, ct) = tm.sin_cos();
                    for pi in 0..self.phi {
                        let mut sum = 0.0;
                        for j in 0..sub {
                            let phi = (pi * sub + j) as f64 * dphi + 0.5 * dphi;
                            let l = glam::DVec3::new(st * phi.cos(), st * phi.sin(), ct);
                            let w = self.frame.to_world(l.as_vec3()).normalize();
                            sum += pdf(w) as f64;
                        }
                        out[ti * self.phi + pi] += sum * band;
                    }
                }
            }
            out
        }
    }

    /// Like [`test_directions`], over [`AxisBins`] around `axis` (put it
    /// at a lobe's peak): `sample` gets two uniform numbers and a third for
    /// choosing a lobe. Returns the p-value and the fraction of samples that
    /// were not None.
    pub fn test_about(
        mut sample: impl FnMut(Vec2, f32) -> Option<Vec3>,
        pdf: impl Fn(Vec3) -> f32,
        n_samples: usize,
        bins: &AxisBins,
    ) -> f64 {
        let mut observed = vec![0.0f64; bins.theta * bins.phi];
        let mut rng = crate::render::sampler::Pcg::new(0x5eed);
        for _ in 0..n_samples {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            if let Some(w) = sample(u, rng.next_f32()) {
                assert!(
                    (w.length() - 1.0).abs() < 1e-3,
                    "sample not normalized: {w:?}"
                );
                observed[bins.bin(w)] += 1.0;
            }
        }
        let expected: Vec<f64> = bins
            .integrate(&pdf, 12)
            .into_iter()
            .map(|e| e * n_samples as f64)
            .collect();
        pooled_p_value(&observed, &expected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Šidák over the sampling-routine tests in this file and the materials.
    const ALPHA: f64 = 0.01 / 10.0;

    #[test]
    fn chi2_uniform_hemisphere() {
        let p = chi2::test_directions(
            |u| Some(uniform_hemisphere(u)),
            |w| if w.z >= 0.0 { INV_2PI } else { 0.0 },
            200_000,
        );
        assert!(p > ALPHA, "p = {p}");
    }

    #[test]
    fn chi2_uniform_sphere() {
        let p = chi2::test_directions(|u| Some(uniform_sphere(u)), |_| INV_4PI, 200_000);
        assert!(p > ALPHA, "p = {p}");
    }

    #[test]
    fn chi2_cosine_hemisphere() {
        let p = chi2::test_directions(
            |u| Some(cosine_hemisphere(u)),
            |w| cosine_hemisphere_pdf(w.z),
            200_000,
        );
        assert!(p > ALPHA, "p = {p}");
    }

    #[test]
    fn chi2_cone() {
        for cos_max in [0.2f32, 0.7, 0.95] {
            let p = chi2::test_directions(
                |u| Some(uniform_cone(u, 1.0 - cos_max)),
                |w| {
                    if w.z >= cos_max {
                        uniform_cone_pdf(1.0 - cos_max)
                    } else {
                        0.0
                    }
                },
                200_000,
            );
            assert!(p > ALPHA, "cos_max {cos_max}: p = {p}");
        }
    }

    #[test]
    fn chi2_detects_a_wrong_pdf() {
        // The test must be able to fail: cosine samples against a uniform pdf.
        let p = chi2::test_directions(
            |u| Some(cosine_hemisphere(u)),
            |w| if w.z >= 0.0 { INV_2PI } else { 0.0 },
            200_000,
        );
        assert!(p < 1e-6, "p = {p}");
    }

    #[test]
    fn triangle_and_disk_samples_are_uniform() {
        // Mean of a uniform point on the triangle (0,0),(1,0),(0,1) is (1/3,1/3);
        // on the disk, E[r²] = 1/2. z-tests with n = 1e5.
        let mut rng = crate::render::sampler::Pcg::new(7);
        let n = 100_000;
        let (mut sx, mut sy, mut sr2, mut sr4) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            let b = uniform_triangle(u);
            assert!(b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 + 1e-6);
            sx += b.x as f64;
            sy += b.y as f64;
            let d = concentric_disk(u);
            assert!(d.length() <= 1.0 + 1e-6);
            let r2 = d.length_squared() as f64;
            sr2 += r2;
            sr4 += r2 * r2;
        }
        let nf = n as f64;
        // Var of a barycentric coordinate on a triangle: 1/18.
        let se_b = (1.0f64 / 18.0).sqrt() / nf.sqrt();
        assert!((sx / nf - 1.0 / 3.0).abs() < 4.0 * se_b);
        assert!((sy / nf - 1.0 / 3.0).abs() < 4.0 * se_b);
        let var_r2 = sr4 / nf - (sr2 / nf).powi(2);
        assert!((sr2 / nf - 0.5).abs() < 4.0 * (var_r2 / nf).sqrt());
    }

    #[test]
    fn power_heuristic_is_safe() {
        assert_eq!(power_heuristic(0.0, 0.0), 0.0);
        assert_eq!(power_heuristic(f32::INFINITY, 1.0), 1.0);
        assert!((power_heuristic(1.0, 1.0) - 0.5).abs() < 1e-7);
    }
}
