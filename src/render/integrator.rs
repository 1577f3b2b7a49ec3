//! The estimators: one path loop, five strategies for the light arriving at
//! each surface point (the `strategy` setting).
//!
//! - `uniform`: directions uniform over the hemisphere, pdf 1/(2π);
//! - `cosine`: cosine-weighted directions, pdf cos θ/π;
//! - `bsdf`: the material's own importance sampling;
//! - `light`: next-event estimation — a point on a light, converted to solid
//!   angle with G(x↔y), and a shadow ray; paths continue by BSDF sampling and
//!   emitters those rays hit are not counted again;
//! - `mis`: light and BSDF samples weighted by the power heuristic.
//!
//! Each strategy is a const parameter of the loop, so the choice costs
//! nothing per sample. Radiance seen directly by the camera is counted by
//! every strategy.
//!
//! Delta (perfectly specular) BSDFs — a smooth mirror, glass — reflect or
//! refract into single directions that neither light sampling nor a
//! uniform or cosine hemisphere direction can ever find. At such a vertex
//! every strategy skips next-event estimation, follows the material's own
//! sample, and counts the emitter that ray finds in full (no MIS weight),
//! exactly as for the camera ray. `uniform` and `cosine` sample the
//! hemisphere on the side the path arrives from, so two-sided reflectors
//! seen from behind work too.

use super::control::covers;
use super::geometry::{max_comp, spawn_origin, Frame, Ray};
use super::light::LightSample;
use super::material::Bsdf;
use super::sampler::{dims, Sampler};
use super::scene::{Interaction, Scene};
use super::warp;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// The `strategy` setting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Strategy {
    Uniform,
    Cosine,
    Bsdf,
    Light,
    #[default]
    Mis,
}

impl Strategy {
    pub const ALL: [Strategy; 5] = [
        Strategy::Uniform,
        Strategy::Cosine,
        Strategy::Bsdf,
        Strategy::Light,
        Strategy::Mis,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Strategy::Uniform => "uniform",
            Strategy::Cosine => "cosine",
            Strategy::Bsdf => "bsdf",
            Strategy::Light => "light",
            Strategy::Mis => "mis",
        }
    }

    /// Whether the strategy samples lights (and so can reach point lights).
    pub fn samples_lights(self) -> bool {
        matches!(self, Strategy::Light | Strategy::Mis)
    }

    pub(crate) const fn id(self) -> u8 {
        self as u8
    }
}

impl std::str::FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        super::parse_name(s, "strategy", &Strategy::ALL, Strategy::name)
    }
}

const UNIFORM: u8 = Strategy::Uniform.id();
const COSINE: u8 = Strategy::Cosine.id();
const LIGHT: u8 = Strategy::Light.id();
const MIS: u8 = Strategy::Mis.id();

/// Path-length settings of the loop.
#[derive(Clone, Copy, Debug)]
pub struct PathParams {
    /// Bounces: 0 = emitted light only, 1 = direct lighting.
    pub max_depth: u32,
    /// Russian roulette after this bounce (0-based) and later.
    pub rr_depth: Option<u32>,
    /// The `direct` control variate at Lambertian vertices (with the light
    /// and mis strategies only; see [`super::control`]).
    pub control_variate: bool,
}

/// Counters a tile keeps while it renders.
#[derive(Clone, Copy, Debug, Default)]
pub struct Counters {
    pub rays: u64,
    pub shadow_rays: u64,
}

/// Weight of emission found by a direction-sampled ray (not at the camera).
#[inline(always)]
fn hit_weight<const ST: u8>(pdf_dir: f32, pdf_light: impl FnOnce() -> f32) -> f32 {
    match ST {
        LIGHT => 0.0,
        MIS => warp::power_heuristic(pdf_dir, pdf_light()),
        _ => 1.0,
    }
}

/// The shadow ray from `it` to the light sample `ls`.
#[inline(always)]
fn shadow_ray(it: &Interaction, ls: &LightSample) -> Ray {
    let o = spawn_origin(it.p, it.p_err, it.ng, ls.wi);
    match ls.target {
        Some(y) => Ray {
            o,
            d: y - o,
            t_max: 1.0,
        },
        None => Ray::new(o, ls.wi),
    }
}

/// The radiance arriving along the camera ray `ray`, estimated with one path.
///
/// `GENERAL` false promises that every material is `Diffuse`, so the BSDF is
/// known at compile time and the loop is the Lambertian one.
#[inline]
pub fn li<S: Sampler, const ST: u8, const GENERAL: bool>(
    scene: &Scene,
    mut ray: Ray,
    sampler: &mut S,
    params: PathParams,
    counters: &mut Counters,
) -> Vec3 {
    let lights = &scene.lights;
    // What the path finds itself (emission, and the control variate's
    // terms) and what its unblocked light samples add, in two sums: the
    // packet loop traces its shadow rays later, in batches, and adds them
    // up in the same order.
    let mut l = Vec3::ZERO;
    let mut l_light = Vec3::ZERO;
    let mut beta = Vec3::ONE;
    // The solid-angle pdf of the direction that made `ray`, and its origin:
    // what MIS needs when the ray finds an emitter.
    let mut pdf_dir = 0.0f32;
    let mut prev_p = ray.o;
    // The ray comes from the camera or a delta bounce: what it finds is
    // counted in full, since no other strategy could have found it.
    let mut specular = true;
    // The lights whose direct light the previous vertex took in closed form
    // (bit i: light i): a ray that finds one of them counts nothing.
    let mut covered = 0u64;
    let mut depth = 0u32;
    loop {
        counters.rays += 1;
        let Some(it) = scene.intersect(&ray) else {
            if let Some(env) = lights.environment {
                let w = if specular {
                    1.0
                } else if covers(covered, env) {
                    0.0
                } else {
                    hit_weight::<ST>(pdf_dir, || {
                        lights.pdf(env, prev_p, ray.d, Vec3::ZERO, Vec3::ZERO)
                    })
                };
                l += beta * lights.environment_radiance(ray.d) * w;
            }
            break;
        };
        let wo = -ray.d;
        let front = wo.dot(it.ng) > 0.0;
        let shape = &scene.shapes[it.shape as usize];
        if front {
            if let Some(light) = shape.light {
                let w = if specular {
                    1.0
                } else if covers(covered, light) {
                    0.0
                } else {
                    hit_weight::<ST>(pdf_dir, || lights.pdf(light, prev_p, ray.d, it.p, it.ng))
                };
                l += beta * scene.emitted(&it) * w;
            }
        }
        if depth >= params.max_depth {
            break;
        }
        let Some(mat) = shape.material else { break };
        let bsdf = if GENERAL {
            scene.bsdf_at(mat, &it)
        } else {
            Bsdf::Lambert(scene.lambert_at(mat, &it))
        };
        if bsdf.one_sided() && !front {
            break; // the back of a one-sided surface is black
        }
        let ns = if GENERAL {
            scene.shading_normal(mat, &it)
        } else {
            it.ns
        };
        let frame = Frame::new(ns);
        let wo_l = frame.to_local(wo);
        let delta = bsdf.is_delta();

        // The control variate: at a Lambertian vertex, the unshadowed
        // direct light of the lights known in closed form is added exactly,
        // and their light samples below estimate only what occluders take.
        covered = 0;
        if (ST == LIGHT || ST == MIS) && params.control_variate && wo_l.z > 0.0 {
            if let Bsdf::Lambert(lambert) = bsdf {
                let (e, mask) = lights.closed.unshadowed(it.p, ns);
                l += beta * lambert.albedo * e * std::f32::consts::FRAC_1_PI;
                covered = mask;
            }
        }

        // Next-event estimation (never for a delta BSDF: it cannot reflect
        // light from a sampled direction).
        if (ST == LIGHT || ST == MIS) && !delta {
            let u_sel = sampler.get1(dims::light_select(depth));
            let u = sampler.get2(dims::light_point(depth));
            if let Some(ls) = lights.sample(it.p, u_sel, u) {
                let wi_l = frame.to_local(ls.wi);
                let li = if ls.varying.is_some() {
                    scene.light_radiance(&ls)
                } else {
                    ls.li
                };
                let f = if li == Vec3::ZERO {
                    Vec3::ZERO
                } else {
                    bsdf.eval(wo_l, wi_l)
                };
                // The geometric and the shading normal must agree on the
                // side of the light, or a shading normal would leak light
                // through the surface.
                let agree = (ls.wi.dot(it.ng) > 0.0) == (wi_l.z > 0.0);
                if covers(covered, ls.light) {
                    // (V − 1) g: what the closed form counted and this
                    // sample finds blocked, taken back.
                    let g = beta * f * ls.li / ls.pdf;
                    if f != Vec3::ZERO && g.is_finite() {
                        let blocked = !agree || {
                            counters.shadow_rays += 1;
                            scene.occluded(&shadow_ray(&it, &ls), ls.prim)
                        };
                        if blocked {
                            l -= g;
                        }
                    }
                } else if f != Vec3::ZERO && agree {
                    counters.shadow_rays += 1;
                    if !scene.occluded(&shadow_ray(&it, &ls), ls.prim) {
                        let w = if ST == MIS && !ls.delta {
                            warp::power_heuristic(ls.pdf, bsdf.pdf(wo_l, wi_l))
                        } else {
                            1.0
                        };
                        l_light += beta * f * li * (w / ls.pdf);
                    }
                }
            }
        }

        // Continue the path. A delta BSDF is followed by its own sample
        // under every strategy: a hemisphere direction would never find its
        // lobe.
        let u = sampler.get2(dims::direction(depth));
        let (wi_l, weight, pdf) = match ST {
            UNIFORM if !delta => {
                let mut wi = warp::uniform_hemisphere(u);
                wi.z = wi.z.copysign(wo_l.z);
                (
                    wi,
                    bsdf.eval(wo_l, wi) * (1.0 / warp::INV_2PI),
                    warp::INV_2PI,
                )
            }
            COSINE if !delta => {
                let mut wi = warp::cosine_hemisphere(u);
                let pdf = warp::cosine_hemisphere_pdf(wi.z);
                if pdf <= 0.0 {
                    break;
                }
                wi.z = wi.z.copysign(wo_l.z);
                (wi, bsdf.eval(wo_l, wi) / pdf, pdf)
            }
            _ => match bsdf.sample(wo_l, u, sampler.get1(dims::lobe(depth))) {
                Some(s) => (s.wi, s.weight, s.pdf),
                None => break,
            },
        };
        let wi = frame.to_world(wi_l).normalize();
        // A shading normal can send a direction to the other side of the
        // geometry than the BSDF meant (through a reflector, or back out of
        // glass): drop it.
        if weight == Vec3::ZERO || (wi.dot(it.ng) > 0.0) != (wi_l.z > 0.0) {
            break;
        }
        beta *= weight;
        pdf_dir = pdf;
        specular = delta;
        prev_p = it.p;
        if params.rr_depth.is_some_and(|rr| depth >= rr) {
            let q = max_comp(beta).min(0.95);
            if sampler.get1(dims::roulette(depth)) >= q {
                break;
            }
            beta /= q;
        }
        depth += 1;
        ray = Ray::new(spawn_origin(it.p, it.p_err, it.ng, wi), wi);
    }
    l + l_light
}
