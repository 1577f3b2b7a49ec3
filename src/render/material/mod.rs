//! Materials and their BSDFs, evaluated in the local shading frame (z is the
//! shading normal, on the front side of the surface). One type per BSDF,
//! each with `eval`, `pdf` and `sample` side by side, agreeing with each
//! other:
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
//! - [`Lambert`] (`diffuse`): one-sided Lambertian.
//! - [`Mirror`] (`conductor` with roughness 0): a perfect mirror, a delta
//!   lobe, with the conductor's Fresnel.
//! - [`Conductor`] (`conductor`, rough): GGX (Trowbridge–Reitz) microfacet
//!   reflector with height-correlated Smith shadowing, sampled by visible
//!   normals (Heitz 2018); Fresnel exact for a complex index η + ik per
//!   channel, or Schlick's from a normal-incidence colour F0.
//! - [`Dielectric`] (`dielectric`): smooth glass, two-sided, exact
//!   dielectric Fresnel; reflection or refraction chosen with probability F
//!   or 1 − F. Refracted radiance is scaled by (η_o/η_i)² (radiance, not
//!   importance, is carried from the camera).
//! - [`Principled`] (`principled`): glTF 2.0 metallic-roughness, a GGX
//!   specular lobe over a Lambertian base weighted by 1 − F, F Schlick's at
//!   the viewing angle in both lobes (which bounds the albedo by 1).
//!
//! A scene's [`Material`] is a [`Bsdf`] and, for glTF materials, the
//! textures that vary it (colour, metallic-roughness, normal map) and its
//! alpha mode; [`Material::bsdf`] gives the BSDF at a hit from the texels
//! looked up there.
//!
//! [`Bsdf`]'s methods keep the Lambertian case inline in the path loop and
//! call out of line for the others, so a scene of diffuse surfaces pays for
//! nothing it does not use.

mod conductor;
mod dielectric;
pub mod ggx;
mod lambert;
mod mirror;
mod principled;

pub use conductor::Conductor;
pub use dielectric::Dielectric;
pub use lambert::Lambert;
pub use mirror::Mirror;
pub use principled::Principled;

use crate::render::texture::UvTransform;
use glam::{Vec2, Vec3};

/// Smallest GGX α (α = roughness²) of a rough lobe: below it the lobe is too
/// narrow for f32, so roughness is clamped to √ALPHA_MIN.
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

/// A BSDF: one of the types above.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bsdf {
    Lambert(Lambert),
    Mirror(Mirror),
    Conductor(Conductor),
    Dielectric(Dielectric),
    Principled(Principled),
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

impl Bsdf {
    /// A Lambertian reflector.
    pub fn lambert(albedo: Vec3) -> Bsdf {
        Bsdf::Lambert(Lambert { albedo })
    }

    /// A conductor: the perfect mirror for `alpha` = 0, else the rough GGX
    /// lobe with that α (≥ [`ALPHA_MIN`]).
    pub fn conductor(fresnel: Fresnel, alpha: f32, two_sided: bool) -> Bsdf {
        if alpha == 0.0 {
            Bsdf::Mirror(Mirror { fresnel, two_sided })
        } else {
            Bsdf::Conductor(Conductor {
                fresnel,
                alpha,
                two_sided,
            })
        }
    }

    /// Smooth glass of relative index `eta`.
    pub fn dielectric(eta: f32) -> Bsdf {
        Bsdf::Dielectric(Dielectric { eta })
    }

    /// glTF metallic-roughness with α = roughness² (≥ [`ALPHA_MIN`]).
    pub fn principled(base_color: Vec3, metallic: f32, alpha: f32, two_sided: bool) -> Bsdf {
        Bsdf::Principled(Principled {
            base_color,
            metallic,
            alpha,
            two_sided,
        })
    }

    /// fr(wo, wi)·|cos θi|, both directions local. Zero for delta lobes.
    #[inline(always)]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        match self {
            Bsdf::Lambert(b) => b.eval(wo, wi),
            _ => self.eval_other(wo, wi),
        }
    }

    /// The solid-angle pdf with which `sample` picks `wi` (0 for delta
    /// lobes).
    #[inline(always)]
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        match self {
            Bsdf::Lambert(b) => b.pdf(wo, wi),
            _ => self.pdf_other(wo, wi),
        }
    }

    /// Importance-samples fr·|cos θ|: `u` picks the direction, `u_lobe` the
    /// lobe (reflection or refraction, specular or diffuse).
    #[inline(always)]
    pub fn sample(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        match self {
            Bsdf::Lambert(b) => b.sample(wo, u),
            _ => self.sample_other(wo, u, u_lobe),
        }
    }

    #[inline(never)]
    fn eval_other(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        match self {
            Bsdf::Lambert(b) => b.eval(wo, wi),
            Bsdf::Mirror(_) | Bsdf::Dielectric(_) => Vec3::ZERO,
            Bsdf::Conductor(b) => b.eval(wo, wi),
            Bsdf::Principled(b) => b.eval(wo, wi),
        }
    }

    #[inline(never)]
    fn pdf_other(&self, wo: Vec3, wi: Vec3) -> f32 {
        match self {
            Bsdf::Lambert(b) => b.pdf(wo, wi),
            Bsdf::Mirror(_) | Bsdf::Dielectric(_) => 0.0,
            Bsdf::Conductor(b) => b.pdf(wo, wi),
            Bsdf::Principled(b) => b.pdf(wo, wi),
        }
    }

    #[inline(never)]
    fn sample_other(&self, wo: Vec3, u: Vec2, u_lobe: f32) -> Option<BsdfSample> {
        match self {
            Bsdf::Lambert(b) => b.sample(wo, u),
            Bsdf::Mirror(b) => b.sample(wo),
            Bsdf::Conductor(b) => b.sample(wo, u),
            Bsdf::Dielectric(b) => Some(b.sample(wo, u_lobe)),
            Bsdf::Principled(b) => b.sample(wo, u, u_lobe),
        }
    }

    /// Whether every direction the BSDF scatters to is a delta lobe (so
    /// light sampling cannot reach it and `eval`/`pdf` are zero).
    #[inline(always)]
    pub fn is_delta(&self) -> bool {
        matches!(self, Bsdf::Mirror(_) | Bsdf::Dielectric(_))
    }

    /// Whether the surface scatters only on its front side (its back is
    /// black).
    #[inline(always)]
    pub fn one_sided(&self) -> bool {
        match self {
            Bsdf::Lambert(_) => true,
            Bsdf::Mirror(Mirror { two_sided, .. })
            | Bsdf::Conductor(Conductor { two_sided, .. })
            | Bsdf::Principled(Principled { two_sided, .. }) => !two_sided,
            Bsdf::Dielectric(_) => false,
        }
    }

    /// The BSDF with the colour a texture multiplies (a diffuse albedo, a
    /// principled base colour) multiplied by `k`. Conductors and glass have
    /// none.
    #[inline]
    pub fn tinted(&self, k: Vec3) -> Bsdf {
        match *self {
            Bsdf::Lambert(Lambert { albedo }) => Bsdf::lambert(albedo * k),
            Bsdf::Principled(p) => Bsdf::Principled(Principled {
                base_color: p.base_color * k,
                ..p
            }),
            other => other,
        }
    }
}

/// A texture as one channel of a material uses it: the texture (an index
/// into the scene's textures), the texture-coordinate set (0 or 1) and
/// glTF's `KHR_texture_transform`, if any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexRef {
    pub texture: u32,
    pub set: u8,
    pub transform: Option<UvTransform>,
}

impl TexRef {
    /// Texture `texture` on set 0, untransformed.
    pub fn plain(texture: u32) -> Self {
        TexRef {
            texture,
            set: 0,
            transform: None,
        }
    }
}

/// glTF's `alphaMode`: how the coverage α (the base colour's alpha ×
/// its texture's) decides whether a ray hits the surface at all.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlphaMode {
    /// Every hit is a hit.
    Opaque,
    /// A hit where α < cutoff is no hit (a cut-out), for every ray.
    Mask { cutoff: f32 },
    /// A hit is kept with probability α (stochastic transparency).
    Blend,
}

/// A material as a scene holds it: a BSDF and, for glTF materials, the
/// textures that vary it over the surface:
///
/// - `texture`: the colour texture (sRGB) its colour is multiplied by (a
///   diffuse albedo, a principled base colour); its alpha multiplies
///   `alpha` into the coverage;
/// - `metal_rough`: glTF's metallic-roughness texture (linear; blue ×
///   metallic factor, green × roughness factor, the factors held here);
/// - `normal`: a tangent-space normal map and its `scale`;
/// - `alpha_mode` and `alpha` (the base colour factor's alpha).
///
/// [`crate::render::scene::Scene::bsdf_at`] is the one place these
/// textures meet the BSDF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    pub bsdf: Bsdf,
    pub texture: Option<TexRef>,
    pub metal_rough: Option<(TexRef, f32, f32)>,
    pub normal: Option<(TexRef, f32)>,
    pub alpha_mode: AlphaMode,
    pub alpha: f32,
}

impl Material {
    /// An untextured, opaque material.
    pub fn new(bsdf: Bsdf) -> Self {
        Material {
            bsdf,
            texture: None,
            metal_rough: None,
            normal: None,
            alpha_mode: AlphaMode::Opaque,
            alpha: 1.0,
        }
    }

    /// The BSDF at a hit where the colour texture gave `colour` (linear
    /// RGB) and the metallic-roughness texture `mr` (linear, G roughness,
    /// B metallic), each when the material has that texture.
    #[inline(always)]
    pub fn bsdf(&self, colour: Option<Vec3>, mr: Option<Vec3>) -> Bsdf {
        let mut b = match colour {
            None => self.bsdf,
            Some(k) => self.bsdf.tinted(k),
        };
        if let (Some(t), Some((_, metallic, roughness)), Bsdf::Principled(p)) =
            (mr, self.metal_rough, &mut b)
        {
            p.metallic = (metallic * t.z).clamp(0.0, 1.0);
            let r = (roughness * t.y).clamp(0.0, 1.0);
            p.alpha = (r * r).max(ALPHA_MIN);
        }
        b
    }

    /// Whether the material is Lambertian (the path loop compiled for
    /// diffuse-only scenes needs every material to be).
    pub fn is_lambert(&self) -> bool {
        matches!(self.bsdf, Bsdf::Lambert(_))
    }

    /// Whether nothing varies over the surface: no texture, opaque.
    pub fn is_plain(&self) -> bool {
        self.texture.is_none()
            && self.metal_rough.is_none()
            && self.normal.is_none()
            && self.alpha_mode == AlphaMode::Opaque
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

#[cfg(test)]
mod tests;
