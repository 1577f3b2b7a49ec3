//! Materials and their BSDFs, evaluated in the local shading frame (z is the
//! shading normal, on the front side of the surface). Only what scenes use
//! is modelled; every BSDF has `eval`, `sample` and `pdf` that agree with
//! each other.
//!
//! ```json
//! "materials": {
//!   "white":  {"type": "diffuse", "albedo": 0.8},
//!   "mirror": {"type": "conductor"},
//!   "gold":   {"type": "conductor", "metal": "gold", "roughness": 0.3},
//!   "glass":  {"type": "dielectric", "ior": 1.5},
//!   "paint":  {"type": "principled", "base_color": [0.8, 0.1, 0.1], "metallic": 0, "roughness": 0.4}
//! }
//! ```
//!
//! A [`Material`] is what the scene holds; [`Material::bsdf`] resolves it at
//! a hit into a [`Bsdf`] — the one place where colours (`albedo`,
//! `base_color`) are looked up, so that a texture can feed them later.
//!
//! - `Diffuse`: one-sided Lambertian.
//! - `Conductor`: a smooth mirror (a delta lobe) or a rough GGX
//!   (Trowbridge–Reitz) microfacet reflector with height-correlated Smith
//!   shadowing, sampled by visible normals (Heitz 2018); Fresnel is either
//!   exact for a complex index η + ik per channel, or Schlick's with a
//!   normal-incidence colour F0.
//! - `Dielectric`: smooth glass, two-sided, exact dielectric Fresnel;
//!   reflection or refraction chosen with probability F or 1 − F. Refracted
//!   radiance is scaled by (η_o/η_i)² (radiance, not importance, is carried
//!   from the camera), so radiance/η² is conserved across the boundary.
//! - `Principled`: glTF 2.0 metallic-roughness: a GGX specular lobe with
//!   F0 = mix(0.04, base_color, metallic) over a Lambertian base of colour
//!   (1 − metallic)·base_color, weighted by (1 − F). F is Schlick's at the
//!   viewing angle, F(n·ωo), in both lobes, which bounds the albedo exactly:
//!   F·1 + (1 − F)·1 ≤ 1 (glTF's F(ωo·h) inside the diffuse weight can
//!   exceed 1 at grazing angles). Lobes are chosen by the sample `u_lobe`
//!   with a probability from their weights; the pdf is the mixture's.

use super::geometry::luminance;
use super::warp;
use glam::{Vec2, Vec3};
use std::f32::consts::{FRAC_1_PI, PI};

/// Smallest GGX α (α = roughness²) of a rough lobe: below it the lobe is too
/// narrow for f32, so principled roughness is clamped to √ALPHA_MIN.
pub const ALPHA_MIN: f32 = 1e-3;

/// How a reflector's Fresnel term is computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fresnel {
    /// Schlick's approximation with normal-incidence reflectance `f0`.
    Schlick(Vec3),
    /// Exact Fresnel of a conductor with complex index η + ik (per channel)
    /// under air.
    Complex { eta: Vec3, k: Vec3 },
}

impl Fresnel {
    #[inline]
    pub fn eval(&self, cos_theta: f32) -> Vec3 {
        match *self {
            Fresnel::Schlick(f0) => schlick(f0, cos_theta),
            Fresnel::Complex { eta, k } => Vec3::new(
                fresnel_conductor(cos_theta, eta.x, k.x),
                fresnel_conductor(cos_theta, eta.y, k.y),
                fresnel_conductor(cos_theta, eta.z, k.z),
            ),
        }
    }
}

/// A material as the scene holds it.
#[derive(Clone, Debug)]
pub enum Material {
    /// One-sided Lambertian reflector: fr = albedo/π on the front, black
    /// behind.
    Diffuse { albedo: Vec3 },
    /// A metal: `alpha` = 0 is a perfect mirror (delta lobe), otherwise GGX
    /// with that α (≥ [`ALPHA_MIN`]).
    Conductor {
        fresnel: Fresnel,
        alpha: f32,
        two_sided: bool,
    },
    /// Smooth glass of relative index `eta` (inside over outside, i.e. the
    /// side the normal points to is outside).
    Dielectric { eta: f32 },
    /// glTF metallic-roughness; `alpha` = roughness², ≥ [`ALPHA_MIN`].
    Principled {
        base_color: Vec3,
        metallic: f32,
        alpha: f32,
        two_sided: bool,
    },
}

/// A BSDF at one hit, with every colour resolved.
#[derive(Clone, Copy, Debug)]
pub enum Bsdf {
    Diffuse {
        albedo: Vec3,
    },
    Conductor {
        fresnel: Fresnel,
        alpha: f32,
        two_sided: bool,
    },
    Dielectric {
        eta: f32,
    },
    Principled {
        /// F0 = mix(0.04, base_color, metallic).
        f0: Vec3,
        /// (1 − metallic)·base_color.
        diffuse: Vec3,
        alpha: f32,
        two_sided: bool,
    },
}

/// A sampled direction: `weight` = fr·|cos θi| / pdf.
#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    pub wi: Vec3,
    pub weight: Vec3,
    /// Solid-angle pdf; for a delta lobe, the probability of having chosen
    /// it.
    pub pdf: f32,
    /// A perfectly specular direction, which no other strategy can find.
    pub delta: bool,
}

impl Material {
    /// The BSDF of the material, with its constant colours (a textured
    /// colour is applied first by [`Material::tinted`], see
    /// `Scene::material_at`).
    #[inline(always)]
    pub fn bsdf(&self) -> Bsdf {
        match *self {
            Material::Diffuse { albedo } => Bsdf::Diffuse { albedo },
            Material::Conductor {
                fresnel,
                alpha,
                two_sided,
            } => Bsdf::Conductor {
                fresnel,
                alpha,
                two_sided,
            },
            Material::Dielectric { eta } => Bsdf::Dielectric { eta },
            Material::Principled {
                base_color,
                metallic,
                alpha,
                two_sided,
            } => Bsdf::Principled {
                f0: Vec3::splat(0.04).lerp(base_color, metallic),
                diffuse: base_color * (1.0 - metallic),
                alpha,
                two_sided,
            },
        }
    }

    /// The BSDF of a material known to be `Diffuse` (black otherwise):
    /// a path loop for diffuse-only scenes calls this so that every `match`
    /// on the BSDF folds away.
    #[inline(always)]
    pub fn diffuse_bsdf(&self) -> Bsdf {
        Bsdf::Diffuse {
            albedo: match *self {
                Material::Diffuse { albedo } => albedo,
                _ => Vec3::ZERO,
            },
        }
    }

    /// [`Bsdf::eval`] of the material's BSDF.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        self.bsdf().eval(wo, wi)
    }

    /// [`Bsdf::pdf`] of the material's BSDF.
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        self.bsdf().pdf(wo, wi)
    }

    /// [`Bsdf::sample`] of the material's BSDF.
    pub fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        self.bsdf().sample(wo, u, u_lobe)
    }

    /// Whether the material reflects only on its front side.
    pub fn one_sided(&self) -> bool {
        self.bsdf().one_sided()
    }

    /// The material with its colour (a diffuse albedo, a principled base
    /// colour) multiplied by `k`, a texel: how a colour texture applies.
    /// Conductors and glass have no texturable colour.
    #[inline]
    pub fn tinted(&self, k: Vec3) -> Material {
        match *self {
            Material::Diffuse { albedo } => Material::Diffuse { albedo: albedo * k },
            Material::Principled {
                base_color,
                metallic,
                alpha,
                two_sided,
            } => Material::Principled {
                base_color: base_color * k,
                metallic,
                alpha,
                two_sided,
            },
            Material::Conductor { .. } | Material::Dielectric { .. } => self.clone(),
        }
    }
}

/// Mirrors both directions into the upper hemisphere for a two-sided
/// reflector seen from behind; `None` for a one-sided one seen from behind.
#[inline]
fn upper(wo: Vec3, wi: Vec3, two_sided: bool) -> Option<(Vec3, Vec3)> {
    if wo.z > 0.0 {
        Some((wo, wi))
    } else if two_sided && wo.z < 0.0 {
        Some((flip_z(wo), flip_z(wi)))
    } else {
        None
    }
}

#[inline]
fn flip_z(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.y, -v.z)
}

/// The one-sided Lambertian lobe, inlined both in the fast path of the
/// public methods and in the out-of-line general ones.
mod lambert {
    use super::{warp, BsdfSample, FRAC_1_PI};
    use glam::{Vec2, Vec3};

    #[inline(always)]
    pub fn eval(albedo: Vec3, wo: Vec3, wi: Vec3) -> Vec3 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            Vec3::ZERO
        } else {
            albedo * (FRAC_1_PI * wi.z)
        }
    }

    #[inline(always)]
    pub fn pdf(wo: Vec3, wi: Vec3) -> f32 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            0.0
        } else {
            warp::cosine_hemisphere_pdf(wi.z)
        }
    }

    #[inline(always)]
    pub fn sample(albedo: Vec3, wo: Vec3, u: Vec2) -> Option<BsdfSample> {
        if wo.z <= 0.0 {
            return None;
        }
        let wi = warp::cosine_hemisphere(u);
        let pdf = warp::cosine_hemisphere_pdf(wi.z);
        if pdf <= 0.0 {
            return None;
        }
        Some(BsdfSample {
            wi,
            weight: albedo,
            pdf,
            delta: false,
        })
    }
}

impl Bsdf {
    // The public methods keep the Lambertian case inline in the path loop
    // and call out for the others, so a scene of diffuse surfaces pays for
    // nothing it does not use.

    /// fr(wo, wi)·|cos θi|, both directions local. Zero for delta lobes.
    #[inline(always)]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        match *self {
            Bsdf::Diffuse { albedo } => lambert::eval(albedo, wo, wi),
            _ => self.eval_any(wo, wi),
        }
    }

    /// The solid-angle pdf with which `sample` picks `wi` (0 for delta
    /// lobes).
    #[inline(always)]
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        match *self {
            Bsdf::Diffuse { .. } => lambert::pdf(wo, wi),
            _ => self.pdf_any(wo, wi),
        }
    }

    /// Importance-samples fr·|cos θ|: `u` picks the direction, `u_lobe` the
    /// lobe (reflection or refraction, specular or diffuse).
    #[inline(always)]
    pub fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        match *self {
            Bsdf::Diffuse { albedo } => lambert::sample(albedo, wo, u),
            _ => self.sample_any(wo, u, u_lobe),
        }
    }

    /// [`Bsdf::eval`] for every case.
    #[inline(never)]
    fn eval_any(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        match *self {
            Bsdf::Diffuse { albedo } => lambert::eval(albedo, wo, wi),
            Bsdf::Conductor {
                fresnel,
                alpha,
                two_sided,
            } => {
                if alpha == 0.0 {
                    return Vec3::ZERO;
                }
                let Some((wo, wi)) = upper(wo, wi, two_sided) else {
                    return Vec3::ZERO;
                };
                match ggx::half(wo, wi) {
                    Some(h) => fresnel.eval(wo.dot(h)) * ggx::eval_no_fresnel(alpha, wo, wi, h),
                    None => Vec3::ZERO,
                }
            }
            Bsdf::Dielectric { .. } => Vec3::ZERO,
            Bsdf::Principled {
                f0,
                diffuse,
                alpha,
                two_sided,
            } => {
                let Some((wo, wi)) = upper(wo, wi, two_sided) else {
                    return Vec3::ZERO;
                };
                let Some(h) = ggx::half(wo, wi) else {
                    return Vec3::ZERO;
                };
                let f = schlick(f0, wo.z);
                f * ggx::eval_no_fresnel(alpha, wo, wi, h)
                    + (Vec3::ONE - f) * diffuse * (FRAC_1_PI * wi.z)
            }
        }
    }

    /// [`Bsdf::pdf`] for every case.
    #[inline(never)]
    fn pdf_any(&self, wo: Vec3, wi: Vec3) -> f32 {
        match *self {
            Bsdf::Diffuse { .. } => lambert::pdf(wo, wi),
            Bsdf::Conductor {
                alpha, two_sided, ..
            } => {
                if alpha == 0.0 {
                    return 0.0;
                }
                match upper(wo, wi, two_sided) {
                    Some((wo, wi)) => ggx::half(wo, wi).map_or(0.0, |h| ggx::pdf(alpha, wo, h)),
                    None => 0.0,
                }
            }
            Bsdf::Dielectric { .. } => 0.0,
            Bsdf::Principled {
                f0,
                diffuse,
                alpha,
                two_sided,
            } => {
                let Some((wo, wi)) = upper(wo, wi, two_sided) else {
                    return 0.0;
                };
                let Some(h) = ggx::half(wo, wi) else {
                    return 0.0;
                };
                let ps = principled_specular_prob(f0, diffuse, wo.z);
                ps * ggx::pdf(alpha, wo, h) + (1.0 - ps) * warp::cosine_hemisphere_pdf(wi.z)
            }
        }
    }

    /// [`Bsdf::sample`] for every case.
    #[inline(never)]
    fn sample_any(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        match *self {
            Bsdf::Diffuse { albedo } => lambert::sample(albedo, wo, u),
            Bsdf::Conductor {
                fresnel,
                alpha,
                two_sided,
            } => {
                let back = wo.z < 0.0;
                let (wo, _) = upper(wo, wo, two_sided)?;
                let s = if alpha == 0.0 {
                    BsdfSample {
                        wi: Vec3::new(-wo.x, -wo.y, wo.z),
                        weight: fresnel.eval(wo.z),
                        pdf: 1.0,
                        delta: true,
                    }
                } else {
                    let h = ggx::sample_visible_normal(alpha, wo, u);
                    let wi = reflect(wo, h);
                    if wi.z <= 0.0 {
                        return None;
                    }
                    let pdf = ggx::pdf(alpha, wo, h);
                    if pdf.is_nan() || pdf <= 0.0 {
                        return None;
                    }
                    BsdfSample {
                        wi,
                        weight: fresnel.eval(wo.dot(h)) * ggx::weight_no_fresnel(alpha, wo, wi),
                        pdf,
                        delta: false,
                    }
                };
                Some(if back {
                    BsdfSample {
                        wi: flip_z(s.wi),
                        ..s
                    }
                } else {
                    s
                })
            }
            Bsdf::Dielectric { eta } => Some(sample_dielectric(eta, wo, u_lobe)),
            Bsdf::Principled {
                f0,
                diffuse,
                alpha,
                two_sided,
            } => {
                let back = wo.z < 0.0;
                let (wo_u, _) = upper(wo, wo, two_sided)?;
                let ps = principled_specular_prob(f0, diffuse, wo_u.z);
                let wi = if u_lobe < ps {
                    reflect(wo_u, ggx::sample_visible_normal(alpha, wo_u, u))
                } else {
                    warp::cosine_hemisphere(u)
                };
                if wi.z <= 0.0 {
                    return None;
                }
                let wi = if back { flip_z(wi) } else { wi };
                let pdf = self.pdf(wo, wi);
                if pdf.is_nan() || pdf <= 0.0 {
                    return None;
                }
                Some(BsdfSample {
                    wi,
                    weight: self.eval(wo, wi) / pdf,
                    pdf,
                    delta: false,
                })
            }
        }
    }

    /// Whether every direction the BSDF scatters to is a delta lobe (so
    /// light sampling cannot reach it and `eval`/`pdf` are zero).
    #[inline(always)]
    pub fn is_delta(&self) -> bool {
        match *self {
            Bsdf::Diffuse { .. } | Bsdf::Principled { .. } => false,
            Bsdf::Conductor { alpha, .. } => alpha == 0.0,
            Bsdf::Dielectric { .. } => true,
        }
    }

    /// Whether the surface scatters only on its front side (its back is
    /// black).
    #[inline(always)]
    pub fn one_sided(&self) -> bool {
        match *self {
            Bsdf::Diffuse { .. } => true,
            Bsdf::Conductor { two_sided, .. } | Bsdf::Principled { two_sided, .. } => !two_sided,
            Bsdf::Dielectric { .. } => false,
        }
    }
}

/// Probability of sampling the specular lobe of a principled BSDF: its share
/// of the two lobes' weights at this viewing angle.
#[inline]
fn principled_specular_prob(f0: Vec3, diffuse: Vec3, cos_o: f32) -> f32 {
    let f = schlick(f0, cos_o);
    let s = luminance(f);
    let d = luminance((Vec3::ONE - f) * diffuse);
    if s + d > 0.0 {
        s / (s + d)
    } else {
        1.0
    }
}

/// Mirror `wo` about `n`.
#[inline]
pub fn reflect(wo: Vec3, n: Vec3) -> Vec3 {
    2.0 * wo.dot(n) * n - wo
}

/// Schlick's Fresnel: f0 + (1 − f0)(1 − cos θ)⁵.
#[inline]
pub fn schlick(f0: Vec3, cos_theta: f32) -> Vec3 {
    let m = (1.0 - cos_theta.clamp(0.0, 1.0)).max(0.0);
    let m2 = m * m;
    f0 + (Vec3::ONE - f0) * (m2 * m2 * m)
}

/// Exact unpolarized Fresnel reflectance of a dielectric interface of
/// relative index `eta` (the side the normal points to has index 1).
/// `cos_i` is signed: negative means the light arrives from inside, where
/// total internal reflection gives 1.
#[inline]
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let (cos_i, eta) = if cos_i < 0.0 {
        (-cos_i, 1.0 / eta)
    } else {
        (cos_i, eta)
    };
    let cos_i = cos_i.min(1.0);
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
    let r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    0.5 * (r_parl * r_parl + r_perp * r_perp)
}

/// Exact unpolarized Fresnel reflectance of a conductor of complex index
/// η + ik under a medium of index 1, at incidence cos θ ∈ [0, 1] (the
/// closed form for |r_s|² and |r_p|² in real arithmetic).
#[inline]
pub fn fresnel_conductor(cos_theta: f32, eta: f32, k: f32) -> f32 {
    let c = cos_theta.clamp(0.0, 1.0);
    let c2 = c * c;
    let s2 = 1.0 - c2;
    let (eta2, k2) = (eta * eta, k * k);
    let t0 = eta2 - k2 - s2;
    let a2b2 = (t0 * t0 + 4.0 * eta2 * k2).max(0.0).sqrt();
    let t1 = a2b2 + c2;
    let a = (0.5 * (a2b2 + t0)).max(0.0).sqrt();
    let t2 = 2.0 * c * a;
    let rs = (t1 - t2) / (t1 + t2);
    let t3 = c2 * a2b2 + s2 * s2;
    let t4 = t2 * s2;
    let rp = rs * (t3 - t4) / (t3 + t4);
    let r = 0.5 * (rp + rs);
    // At grazing incidence both terms are 0/0-free but may round past 1.
    if r.is_finite() {
        r.clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// Smooth dielectric: reflect with probability F, refract otherwise. Both
/// weights are F/F and (1 − F)/(1 − F) times the radiance scaling, so a
/// sample carries exactly 1 (reflection) or (η_o/η_i)² (refraction).
#[inline]
fn sample_dielectric(eta: f32, wo: Vec3, u_lobe: f32) -> BsdfSample {
    let f = fresnel_dielectric(wo.z, eta);
    if u_lobe < f || f >= 1.0 {
        return BsdfSample {
            wi: Vec3::new(-wo.x, -wo.y, wo.z),
            weight: Vec3::ONE,
            pdf: f,
            delta: true,
        };
    }
    // η_t/η_i for light crossing from wi's side to wo's side.
    let (etap, sign) = if wo.z >= 0.0 {
        (eta, 1.0)
    } else {
        (1.0 / eta, -1.0)
    };
    let cos_o = wo.z.abs();
    let sin2_t = (1.0 - cos_o * cos_o).max(0.0) / (etap * etap);
    let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
    let wi = (-wo / etap + Vec3::new(0.0, 0.0, sign * (cos_o / etap - cos_t))).normalize();
    BsdfSample {
        wi,
        weight: Vec3::splat(1.0 / (etap * etap)),
        pdf: 1.0 - f,
        delta: true,
    }
}

/// The GGX (Trowbridge–Reitz) microfacet distribution, isotropic, with
/// height-correlated Smith shadowing, in the upper hemisphere of the local
/// frame (wo.z > 0).
pub mod ggx {
    use super::*;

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
}

#[cfg(test)]
mod tests;
