//! Light sources and next-event estimation: area emitters (any shape with
//! `emission`), point lights, and an environment: constant, or an HDR map
//! ([`super::envmap`]).
//!
//! A light is chosen with probability proportional to its power (an area
//! light of triangles: one of its triangles, with its light's probability
//! times its share of the area, by one alias table over every piece), then a
//! point on it: uniformly by area for triangles and disks, uniformly in the
//! cone of directions it subtends for spheres seen from outside (by area from
//! inside); a direction by the map's luminance × solid angle for an
//! environment map. [`Lights::pdf`] returns the same density for a direction
//! that BSDF sampling found, so the two can be combined by MIS, and
//! [`Lights::environment_radiance`] the radiance of a ray that escapes.

use super::alias::AliasTable;
use super::control::ClosedForms;
use super::envmap::MapLight;
use super::geometry::{affine_error, barycentric_error, gamma, luminance, spawn_origin, Ray};
use super::shape::{Disk, Sphere};
use super::warp;
use glam::{Vec2, Vec3};
use std::f32::consts::PI;

/// Where the emitting area of an area light is, with the primitives it is
/// in the accel (their index in the list the accel was built from), which a
/// shadow ray aimed at it skips.
#[derive(Clone, Debug)]
pub enum Emitter {
    /// Triangles (chosen among by [`Lights`]'s alias table, in proportion
    /// to their area), their unit normals and their total area.
    Triangles {
        tris: Vec<[Vec3; 3]>,
        normals: Vec<Vec3>,
        area: f32,
        prims: Vec<u32>,
    },
    Sphere {
        sphere: Sphere,
        prim: u32,
    },
    Disk {
        disk: Disk,
        prim: u32,
    },
}

#[derive(Clone, Debug)]
pub enum Light {
    /// One-sided area emitter of radiance `le`, constant unless `varying`
    /// names the shape whose emissive texture or coverage makes it vary
    /// over the surface: then `le` is its mean (which only weighs the
    /// light's choice) and the sample's radiance comes from
    /// [`crate::render::scene::Scene::light_radiance`] at the point.
    Area {
        emitter: Emitter,
        le: Vec3,
        varying: Option<u32>,
    },
    /// Radiant intensity `intensity` (W/sr) at `p`.
    Point { p: Vec3, intensity: Vec3 },
    /// Constant radiance from every direction that escapes the scene.
    Environment { radiance: Vec3 },
    /// Radiance from an HDR map, by the direction a ray escapes in.
    EnvironmentMap(MapLight),
}

/// A sampled light contribution at a reference point.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the reference point towards the light.
    pub wi: Vec3,
    /// Radiance (or intensity/dist² for a point light) arriving along `wi`.
    pub li: Vec3,
    /// Solid-angle pdf including the choice of light; for a delta light,
    /// only the probability of choosing it.
    pub pdf: f32,
    /// A point light: no other strategy can find it, so no MIS.
    pub delta: bool,
    /// The shadow-ray target (offset off the light's surface), or None for
    /// a direction to infinity.
    pub target: Option<Vec3>,
    /// The primitive the target lies on, which the shadow ray must not test
    /// (see [`crate::render::accel::Accel::occluded`]).
    pub prim: Option<u32>,
    /// The index of the light in [`Lights::list`] (set by
    /// [`Lights::sample`]).
    pub light: u32,
    /// For an emitter whose radiance varies over its surface: its shape
    /// and the barycentrics of the point on the triangle `prim`.
    pub varying: Option<(u32, Vec2)>,
}

pub struct Lights {
    pub list: Vec<Light>,
    /// Probability of choosing each light.
    pmf: Vec<f32>,
    /// What light sampling chooses among: each triangle of an area light of
    /// triangles (its light's index and its own), and every other light
    /// whole — with probability pmf(light) × the piece's share of its
    /// light's area, by an alias table, so one uniform number and no search
    /// picks the piece whatever the number of emitting triangles.
    pieces: Vec<(u32, u32)>,
    alias: AliasTable,
    pub environment: Option<u32>,
    /// The lights whose unshadowed light is known in closed form (for the
    /// `direct` control variate).
    pub closed: ClosedForms,
}

impl Lights {
    /// `scene_radius`: radius of the scene's bounding sphere, used for the
    /// environment's power.
    pub fn new(list: Vec<Light>, scene_radius: f32) -> Self {
        let power: Vec<f32> = list.iter().map(|l| l.power(scene_radius)).collect();
        let total: f64 = power.iter().map(|&p| p as f64).sum();
        let pmf: Vec<f32> = if total > 0.0 {
            power.iter().map(|&p| (p as f64 / total) as f32).collect()
        } else {
            vec![1.0 / list.len().max(1) as f32; list.len()]
        };
        let mut pieces = Vec::new();
        let mut weights = Vec::new();
        for (i, l) in list.iter().enumerate() {
            match l {
                Light::Area {
                    emitter: Emitter::Triangles { tris, area, .. },
                    ..
                } => {
                    for (t, tri) in tris.iter().enumerate() {
                        let a = 0.5 * (tri[1] - tri[0]).cross(tri[2] - tri[0]).length() as f64;
                        pieces.push((i as u32, t as u32));
                        weights.push(pmf[i] as f64 * a / *area as f64);
                    }
                }
                _ => {
                    pieces.push((i as u32, 0));
                    weights.push(pmf[i] as f64);
                }
            }
        }
        let alias = AliasTable::new(&weights);
        let environment = list
            .iter()
            .position(|l| matches!(l, Light::Environment { .. } | Light::EnvironmentMap(_)))
            .map(|i| i as u32);
        let closed = ClosedForms::new(&list, &power);
        Lights {
            list,
            pmf,
            pieces,
            alias,
            environment,
            closed,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Probability that light `i` is the one sampled.
    #[inline]
    pub fn pmf(&self, i: u32) -> f32 {
        self.pmf[i as usize]
    }

    /// Samples a light and a point on it as seen from `p`: `u_select`
    /// chooses the piece, `u` the point on it.
    #[inline]
    pub fn sample(&self, p: Vec3, u_select: f32, u: Vec2) -> Option<LightSample> {
        if self.pieces.is_empty() {
            return None;
        }
        let (i, piece) = self.pieces[self.alias.sample(u_select)];
        let sel = self.pmf[i as usize];
        if sel <= 0.0 {
            return None;
        }
        let mut s = self.list[i as usize].sample(p, piece, u)?;
        s.pdf *= sel;
        s.light = i;
        Some(s)
    }

    /// The radiance of the environment along direction `dir` (a ray that
    /// escaped the scene): zero without an environment. The one lookup for
    /// escaped rays, the same that light sampling uses.
    #[inline]
    pub fn environment_radiance(&self, dir: Vec3) -> Vec3 {
        match self.environment.map(|i| &self.list[i as usize]) {
            Some(Light::Environment { radiance }) => *radiance,
            Some(Light::EnvironmentMap(map)) => map.radiance(dir),
            _ => Vec3::ZERO,
        }
    }

    /// The pieces light sampling chooses among, and their alias table (see
    /// the field's doc): for lanes that sample them by gathers.
    pub fn pieces(&self) -> (&[(u32, u32)], &AliasTable) {
        (&self.pieces, &self.alias)
    }

    /// The pdf `sample` would give to direction `wi` from `p` reaching light
    /// `i` at point `y` with surface normal `ny` (ignored for the
    /// environment).
    #[inline]
    pub fn pdf(&self, i: u32, p: Vec3, wi: Vec3, y: Vec3, ny: Vec3) -> f32 {
        self.pmf[i as usize] * self.list[i as usize].pdf(p, wi, y, ny)
    }
}

impl Light {
    fn power(&self, scene_radius: f32) -> f32 {
        match self {
            Light::Area { emitter, le, .. } => PI * emitter.area() * luminance(*le),
            Light::Point { intensity, .. } => 4.0 * PI * luminance(*intensity),
            Light::Environment { radiance } => {
                PI * PI * scene_radius * scene_radius * luminance(*radiance)
            }
            // The same, for the map's mean radiance over the sphere.
            Light::EnvironmentMap(map) => {
                PI * PI * scene_radius * scene_radius * luminance(map.mean_radiance())
            }
        }
    }

    /// A point on the light as seen from `p`; `piece` is the triangle of
    /// an area light of triangles (ignored for other lights).
    #[inline]
    fn sample(&self, p: Vec3, piece: u32, u: Vec2) -> Option<LightSample> {
        match self {
            Light::Point { p: lp, intensity } => {
                let d = *lp - p;
                let dist2 = d.length_squared();
                if dist2 == 0.0 {
                    return None;
                }
                Some(LightSample {
                    wi: d / dist2.sqrt(),
                    li: *intensity / dist2,
                    pdf: 1.0,
                    delta: true,
                    target: Some(*lp),
                    prim: None,
                    light: 0,
                    varying: None,
                })
            }
            Light::Environment { radiance } => {
                let wi = warp::uniform_sphere(u);
                Some(LightSample {
                    wi,
                    li: *radiance,
                    pdf: warp::INV_4PI,
                    delta: false,
                    target: None,
                    prim: None,
                    light: 0,
                    varying: None,
                })
            }
            Light::EnvironmentMap(map) => {
                let (wi, li, pdf) = map.sample(u)?;
                Some(LightSample {
                    wi,
                    li,
                    pdf,
                    delta: false,
                    target: None,
                    prim: None,
                    light: 0,
                    varying: None,
                })
            }
            Light::Area {
                emitter,
                le,
                varying,
            } => {
                if let Emitter::Sphere { sphere: s, prim } = emitter {
                    if s.flip && outside(s, p) {
                        // Outside an inward-facing sphere, every point of
                        // its front is behind its near side.
                        return None;
                    }
                    if let Some(sample) = sample_sphere_cone(s, *prim, p, u, *le) {
                        return Some(sample);
                    }
                }
                let (y, ny, y_err, prim, bary) = emitter.sample_area(piece, u);
                let d = y - p;
                let dist2 = d.length_squared();
                if dist2 == 0.0 {
                    return None;
                }
                let wi = d / dist2.sqrt();
                let cos_l = -wi.dot(ny);
                if cos_l <= 0.0 {
                    return None; // the back of a one-sided emitter
                }
                let pdf = dist2 / (cos_l * emitter.area());
                if !(pdf > 0.0 && pdf.is_finite()) {
                    return None;
                }
                Some(LightSample {
                    wi,
                    li: *le,
                    pdf,
                    delta: false,
                    target: Some(spawn_origin(y, y_err, ny, -wi)),
                    prim: Some(prim),
                    light: 0,
                    varying: varying.map(|s| (s, bary)),
                })
            }
        }
    }

    #[inline]
    fn pdf(&self, p: Vec3, wi: Vec3, y: Vec3, ny: Vec3) -> f32 {
        match self {
            Light::Point { .. } => 0.0,
            Light::Environment { .. } => warp::INV_4PI,
            Light::EnvironmentMap(map) => map.pdf(wi),
            Light::Area { emitter, .. } => {
                if let Emitter::Sphere { sphere: s, .. } = emitter {
                    if let Some(one_minus_cos) = sphere_cone(s, p) {
                        return warp::uniform_cone_pdf(one_minus_cos);
                    }
                }
                let dist2 = (y - p).length_squared();
                let cos_l = wi.dot(ny).abs();
                if cos_l == 0.0 {
                    return 0.0;
                }
                dist2 / (cos_l * emitter.area())
            }
        }
    }

    /// Whether the light is a delta (point) light, reachable only by light
    /// sampling.
    pub fn is_delta(&self) -> bool {
        matches!(self, Light::Point { .. })
    }
}

impl Emitter {
    pub fn area(&self) -> f32 {
        match self {
            Emitter::Triangles { area, .. } => *area,
            Emitter::Sphere { sphere, .. } => sphere.area(),
            Emitter::Disk { disk, .. } => disk.area,
        }
    }

    /// A uniformly distributed point on the emitter (on triangle `piece` of
    /// an emitter of triangles): the point, its front normal, the point's
    /// error bound, the primitive it is on and (on a triangle) its
    /// barycentrics.
    #[inline]
    fn sample_area(&self, piece: u32, u: Vec2) -> (Vec3, Vec3, Vec3, u32, Vec2) {
        match self {
            Emitter::Triangles {
                tris,
                normals,
                prims,
                ..
            } => {
                let i = piece as usize;
                let t = &tris[i];
                let b = warp::uniform_triangle(u);
                let b0 = 1.0 - b.x - b.y;
                let y = t[0] * b0 + t[1] * b.x + t[2] * b.y;
                (
                    y,
                    normals[i],
                    barycentric_error(t, b0, b.x, b.y),
                    prims[i],
                    b,
                )
            }
            Emitter::Sphere { sphere: s, prim } => {
                let n = warp::uniform_sphere(u);
                let y = s.center + n * s.radius;
                let err = (s.center.abs() + (n * s.radius).abs()) * gamma(5);
                (y, if s.flip { -n } else { n }, err, *prim, Vec2::ZERO)
            }
            Emitter::Disk { disk: d, prim } => {
                let l = warp::concentric_disk(u);
                let local = Vec3::new(l.x, l.y, 0.0);
                (
                    d.point(l),
                    d.n,
                    affine_error(&d.to_world, local),
                    *prim,
                    Vec2::ZERO,
                )
            }
        }
    }
}

/// Whether `p` is certainly outside the sphere: farther from its centre than
/// the radius plus the error bound of points computed on its surface (so a
/// shading point on the sphere itself counts as on it, not outside).
#[inline]
fn outside(s: &Sphere, p: Vec3) -> bool {
    let err = 2.0 * gamma(5) * (s.center.abs().max_element() + s.radius);
    (p - s.center).length_squared() > (s.radius + err) * (s.radius + err)
}

/// For a point outside the (outward-facing) sphere: 1 − cos θmax of the
/// cone it subtends, computed without cancellation for tiny spheres.
#[inline]
pub fn sphere_cone(s: &Sphere, p: Vec3) -> Option<f32> {
    if s.flip {
        return None;
    }
    let dist2 = (p - s.center).length_squared();
    let r2 = s.radius * s.radius;
    if dist2 <= r2 * 1.0001 {
        return None;
    }
    let sin2 = r2 / dist2;
    // 1 − √(1 − x): exact form x / (1 + √(1 − x)) has no cancellation.
    Some(sin2 / (1.0 + (1.0 - sin2).max(0.0).sqrt()))
}

/// A direction in the cone `s` subtends from `p` (outside it), and the near
/// point of the sphere along it, which the segment from `p` meets first.
#[inline]
fn sample_sphere_cone(s: &Sphere, prim: u32, p: Vec3, u: Vec2, le: Vec3) -> Option<LightSample> {
    let one_minus_cos = sphere_cone(s, p)?;
    let axis = (s.center - p).normalize();
    let frame = super::geometry::Frame::new(axis);
    let wi = frame
        .to_world(warp::uniform_cone(u, one_minus_cos))
        .normalize();
    // Where the direction meets the sphere: the near root; if the cone edge
    // grazes past it numerically, use the tangent point.
    let ray = Ray::new(p, wi);
    let t = s.intersect(&ray).unwrap_or_else(|| (s.center - p).dot(wi));
    let (y, ny) = s.surface(ray.at(t));
    let y_err = (s.center.abs() + (y - s.center).abs()) * gamma(5);
    Some(LightSample {
        wi,
        li: le,
        pdf: warp::uniform_cone_pdf(one_minus_cos),
        delta: false,
        target: Some(spawn_origin(y, y_err, ny, -wi)),
        prim: Some(prim),
        light: 0,
        varying: None,
    })
}
