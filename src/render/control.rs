//! Control variates for direct light (the `control_variate` setting).
//!
//! The light a Lambertian point x with normal n receives from an emitter of
//! constant radiance Le, if nothing were in the way, is known exactly:
//!
//!   E_g(x) = Le · Ω⊥(x),   Ω⊥ = ∫ over the emitter's directions of cos⁺θ dω,
//!
//! the emitter's projected solid angle. For a polygon clipped to x's upper
//! hemisphere it is Lambert's formula, Ω⊥ = ½ |Σ_edges γ_i n · ĉ_i|, where
//! γ_i is the angle the edge (v_i, v_{i+1}) subtends at x and ĉ_i the unit
//! normal of the plane through x and the edge; for a sphere of angular
//! radius α whose centre is at θ from n and wholly above the horizon,
//! Ω⊥ = π sin²α cos θ.
//!
//! With g the unshadowed integrand (V = 1) as the control variate, the
//! reflected direct light is
//!
//!   L_direct = ρ/π · [Σ_lights E_g + (1/N) Σ_samples (V − 1) Le cos θ / p],
//!
//! so only the shadowed difference is estimated, by light sampling. The
//! estimate is unbiased whatever the occluders, and exactly noise-free
//! where nothing occludes the light. An emitter covered this way at a
//! vertex is not also counted when a BSDF-sampled ray finds it.
//!
//! What has no closed form here falls back to plain light sampling (and
//! MIS), never to a biased guess: a sphere that straddles the horizon, a
//! disk, an emitter with an emissive texture, an environment map, a light far down the power order once the
//! budget of [`MAX_PIECES`] polygons is spent (each costs a few atan2 per
//! vertex), and every vertex that is not Lambertian.
//!
//! A constant environment has a closed form too (Ω⊥ = π), but it is left to
//! plain sampling on purpose: a sky is seldom unoccluded — half of it is
//! under the floor for any wall — and the variance of (V − 1)·g is then
//! that of V·g, with rare large negative samples besides. On the bundled
//! `showcase` with direct light, covering its sky doubled the image's
//! relative MSE; covering only its quad and sphere lowered it by 13%.

use super::light::{Emitter, Light};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The `control_variate` setting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ControlVariate {
    /// Plain Monte Carlo.
    #[default]
    None,
    /// The unshadowed direct light in closed form at Lambertian vertices;
    /// only the shadowed difference is estimated.
    Direct,
}

impl ControlVariate {
    pub const ALL: [ControlVariate; 2] = [ControlVariate::None, ControlVariate::Direct];

    pub fn name(self) -> &'static str {
        match self {
            ControlVariate::None => "none",
            ControlVariate::Direct => "direct",
        }
    }
}

impl std::str::FromStr for ControlVariate {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        super::parse_name(
            s,
            "control variate",
            &ControlVariate::ALL,
            ControlVariate::name,
        )
    }
}

/// Most emitting triangles whose closed form is evaluated at each vertex,
/// over all lights.
pub const MAX_PIECES: usize = 64;

/// The closed form of one light.
#[derive(Clone, Debug)]
enum Form {
    /// Triangles (f64 copies: Lambert's formula cancels heavily for small
    /// or distant polygons), one-sided towards their normal.
    Triangles(Vec<[DVec3; 3]>),
    Sphere {
        center: DVec3,
        radius: f64,
    },
}

/// The lights whose unshadowed direct light is known in closed form, each
/// with its bit in the masks [`ClosedForms::unshadowed`] returns (the
/// light's index, so only the first 64 lights can be covered).
#[derive(Clone, Debug, Default)]
pub struct ClosedForms {
    forms: Vec<(u32, Vec3, Form)>,
}

impl ClosedForms {
    /// The closed forms of `list`, brightest light first (by `power`) until
    /// [`MAX_PIECES`] polygons are taken.
    pub fn new(list: &[Light], power: &[f32]) -> Self {
        let mut order: Vec<usize> = (0..list.len().min(64)).collect();
        order.sort_by(|&a, &b| power[b].total_cmp(&power[a]));
        let mut pieces = 0;
        let mut forms = Vec::new();
        for i in order {
            let (le, form) = match &list[i] {
                Light::Area {
                    emitter: Emitter::Triangles { tris, .. },
                    le,
                    varying: None,
                } => {
                    if pieces + tris.len() > MAX_PIECES {
                        continue;
                    }
                    pieces += tris.len();
                    let tris = tris.iter().map(|t| t.map(|v| v.as_dvec3())).collect();
                    (*le, Form::Triangles(tris))
                }
                Light::Area {
                    emitter: Emitter::Sphere { sphere, .. },
                    le,
                    varying: None,
                } if !sphere.flip => (
                    *le,
                    Form::Sphere {
                        center: sphere.center.as_dvec3(),
                        radius: sphere.radius as f64,
                    },
                ),
                _ => continue,
            };
            forms.push((i as u32, le, form));
        }
        ClosedForms { forms }
    }

    pub fn is_empty(&self) -> bool {
        self.forms.is_empty()
    }

    /// The unshadowed irradiance Σ Le Ω⊥ at `p` with unit normal `n` from
    /// the lights known in closed form there, and the mask of those lights
    /// (bit i: light i). A light missing from the mask (a sphere across the
    /// horizon) is left to plain sampling at this point.
    #[inline]
    pub fn unshadowed(&self, p: Vec3, n: Vec3) -> (Vec3, u64) {
        let (p, n) = (p.as_dvec3(), n.as_dvec3());
        let mut e = DVec3::ZERO;
        let mut mask = 0u64;
        for (i, le, form) in &self.forms {
            let omega = match form {
                Form::Triangles(tris) => tris.iter().map(|t| triangle(p, n, t)).sum(),
                Form::Sphere { center, radius } => match sphere(p, n, *center, *radius) {
                    Some(o) => o,
                    None => continue,
                },
            };
            e += le.as_dvec3() * omega;
            mask |= 1 << i;
        }
        (e.as_vec3(), mask)
    }
}

/// Whether `mask` (from [`ClosedForms::unshadowed`]) covers light `light`.
#[inline(always)]
pub fn covers(mask: u64, light: u32) -> bool {
    mask.checked_shr(light).is_some_and(|m| m & 1 != 0)
}

/// The projected solid angle of the one-sided triangle `tri` (front towards
/// (v1 − v0) × (v2 − v0)) seen from `p` with unit normal `n`: zero from
/// behind or on its plane, else Lambert's formula over the part of it above
/// `p`'s horizon.
pub fn triangle(p: DVec3, n: DVec3, tri: &[DVec3; 3]) -> f64 {
    let v = tri.map(|v| v - p);
    let facing = (v[1] - v[0]).cross(v[2] - v[0]).dot(v[0]);
    if facing >= 0.0 {
        return 0.0; // p is behind the emitter or on its plane
    }
    // Clip to the upper hemisphere n · w ≥ 0 (Sutherland–Hodgman): a
    // triangle cut by a plane keeps at most four vertices.
    let mut poly = [DVec3::ZERO; 4];
    let mut k = 0;
    for i in 0..3 {
        let (a, b) = (v[i], v[(i + 1) % 3]);
        let (ha, hb) = (n.dot(a), n.dot(b));
        if ha >= 0.0 {
            poly[k] = a;
            k += 1;
        }
        if (ha >= 0.0) != (hb >= 0.0) {
            let s = ha / (ha - hb);
            // The crossing point, made exactly horizontal so the edges along
            // the horizon contribute nothing.
            let x = a + (b - a) * s;
            poly[k] = x - n * n.dot(x);
            k += 1;
        }
    }
    if k < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    for i in 0..k {
        let (a, b) = (poly[i], poly[(i + 1) % k]);
        let c = a.cross(b);
        let len = c.length();
        if len > 0.0 {
            // atan2 keeps the angle exact for edges that subtend little.
            sum += len.atan2(a.dot(b)) * n.dot(c) / len;
        }
    }
    // The triangle faces p, so its edges run clockwise as p sees them and
    // the sum is negative.
    (-0.5 * sum).max(0.0)
}

/// The projected solid angle of a sphere seen from outside at `p` with unit
/// normal `n`, or None when it straddles the horizon (no closed form here).
pub fn sphere(p: DVec3, n: DVec3, center: DVec3, radius: f64) -> Option<f64> {
    let d = center - p;
    let dist2 = d.length_squared();
    let r2 = radius * radius;
    if dist2 <= r2 {
        return None; // inside: the light is sampled by area there
    }
    let sin2 = r2 / dist2;
    let cos_theta = n.dot(d) / dist2.sqrt();
    let sin_alpha = sin2.sqrt();
    if cos_theta >= sin_alpha {
        Some(PI * sin2 * cos_theta)
    } else if cos_theta <= -sin_alpha {
        Some(0.0)
    } else {
        None
    }
}

#[cfg(test)]
mod tests;
