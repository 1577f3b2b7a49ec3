//! The GGX (Trowbridge–Reitz) microfacet distribution, isotropic, with
//! height-correlated Smith shadowing, in the upper hemisphere of the local
//! frame (wo.z > 0).

use glam::{Vec2, Vec3};
use std::f32::consts::PI;

/// The half vector of a reflection pair, or None when it is not one
/// (a direction at or below the horizon).
#[inline]
pub fn half(wo: Vec3, wi: Vec3) -> Option<Vec3> {
    if wo.z <= 0.0 || wi.z <= 0.0 {
        return None;
    }
    let h = (wo + wi).normalize_or_zero();
    (h.z > 0.0).then_some(h)
}

/// Normal distribution D(h).
#[inline]
pub fn d(alpha: f32, h: Vec3) -> f32 {
    let a2 = alpha * alpha;
    // cos²θ(α² − 1) + 1 = sin²θ + α²cos²θ, with sin²θ from x and y:
    // 1 − cos²θ would lose it to rounding near the normal, where a
    // narrow lobe varies fastest.
    let t = (h.x * h.x + h.y * h.y) + a2 * (h.z * h.z);
    a2 / (PI * t * t)
}

/// Smith's Λ(w).
#[inline]
pub fn lambda(alpha: f32, w: Vec3) -> f32 {
    let c2 = w.z * w.z;
    let s2 = w.x * w.x + w.y * w.y;
    if s2 == 0.0 {
        return 0.0;
    }
    let a2t2 = alpha * alpha * s2 / c2;
    // (√(1 + a²t²) − 1)/2 without cancellation for small a²t².
    0.5 * a2t2 / ((1.0 + a2t2).sqrt() + 1.0)
}

/// Masking G1(w) = 1/(1 + Λ(w)).
#[inline]
pub fn g1(alpha: f32, w: Vec3) -> f32 {
    1.0 / (1.0 + lambda(alpha, w))
}

/// D·G2/(4 cos θo cos θi)·cos θi: the reflector without its Fresnel.
#[inline]
pub fn eval_no_fresnel(alpha: f32, wo: Vec3, wi: Vec3, h: Vec3) -> f32 {
    let g2 = 1.0 / (1.0 + lambda(alpha, wo) + lambda(alpha, wi));
    d(alpha, h) * g2 / (4.0 * wo.z)
}

/// The pdf of a reflected direction sampled by visible normals:
/// D_wo(h)/(4 wo·h) = G1(wo)·D(h)/(4 cos θo).
#[inline]
pub fn pdf(alpha: f32, wo: Vec3, h: Vec3) -> f32 {
    g1(alpha, wo) * d(alpha, h) / (4.0 * wo.z)
}

/// fr·cos θi/pdf without Fresnel: G2/G1(wo).
#[inline]
pub fn weight_no_fresnel(alpha: f32, wo: Vec3, wi: Vec3) -> f32 {
    let lo = lambda(alpha, wo);
    (1.0 + lo) / (1.0 + lo + lambda(alpha, wi))
}

/// A microfacet normal drawn from the distribution of normals visible
/// from `wo`, D_wo(h) = G1(wo)·max(0, wo·h)·D(h)/cos θo (Heitz 2018).
#[inline]
pub fn sample_visible_normal(alpha: f32, wo: Vec3, u: Vec2) -> Vec3 {
    // Stretch to the hemisphere configuration of α = 1.
    let v = Vec3::new(alpha * wo.x, alpha * wo.y, wo.z).normalize();
    let len2 = v.x * v.x + v.y * v.y;
    let t1 = if len2 > 0.0 {
        Vec3::new(-v.y, v.x, 0.0) / len2.sqrt()
    } else {
        Vec3::X
    };
    let t2 = v.cross(t1);
    // A point on the projected disk, the half of it hidden from v
    // squeezed away.
    let r = u.x.sqrt();
    let phi = 2.0 * PI * u.y;
    let p1 = r * phi.cos();
    let s = 0.5 * (1.0 + v.z);
    let p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * r * phi.sin();
    let nh = p1 * t1 + p2 * t2 + (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt() * v;
    // Unstretch.
    Vec3::new(alpha * nh.x, alpha * nh.y, nh.z.max(1e-7)).normalize()
}
