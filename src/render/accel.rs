//! The acceleration structure: one obvhs CWBVH over every primitive —
//! triangles and the analytic spheres and disks — with closest-hit and
//! shadow (any-hit) queries.
//!
//! Primitives are stored in BVH order with the triangle vertices inline, so a
//! leaf test touches one cache line per triangle and no index table.

use super::geometry::Ray;
use super::shape::{Disk, Sphere, TriRay};
use glam::{Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::CwBvh;
use obvhs::BvhBuildParams;

/// One primitive of the BVH.
#[derive(Clone, Copy, Debug)]
pub enum Prim {
    /// A triangle's vertices and its global triangle id.
    Tri { p: [Vec3; 3], tri: u32 },
    /// Index into the sphere list.
    Sphere(u32),
    /// Index into the disk list.
    Disk(u32),
}

/// What a closest-hit query found.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    /// Index in [`Accel::prims`].
    pub prim: u32,
    /// Barycentrics of the triangle's second and third vertex.
    pub b1: f32,
    pub b2: f32,
}

pub struct Accel {
    bvh: Option<CwBvh>,
    pub prims: Vec<Prim>,
    pub spheres: Vec<Sphere>,
    pub disks: Vec<Disk>,
}

struct Bounded(Aabb);
impl obvhs::Boundable for Bounded {
    fn aabb(&self) -> Aabb {
        self.0
    }
}

impl Accel {
    /// Builds the BVH over `prims` (spheres and disks referenced by index).
    pub fn build(prims: Vec<Prim>, spheres: Vec<Sphere>, disks: Vec<Disk>) -> Self {
        if prims.is_empty() {
            return Accel {
                bvh: None,
                prims,
                spheres,
                disks,
            };
        }
        let boxes: Vec<Bounded> = prims
            .iter()
            .map(|p| Bounded(prim_aabb(p, &spheres, &disks)))
            .collect();
        let bvh = obvhs::cwbvh::builder::build_cwbvh(
            &boxes,
            BvhBuildParams::fast_build(),
            &mut std::time::Duration::default(),
        );
        let ordered = bvh
            .primitive_indices
            .iter()
            .map(|&i| prims[i as usize])
            .collect();
        Accel {
            bvh: Some(bvh),
            prims: ordered,
            spheres,
            disks,
        }
    }

    /// The closest hit along the ray, if any.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        let bvh = self.bvh.as_ref()?;
        let tr = TriRay::new(ray);
        let oray = obvhs::ray::Ray::new(Vec3A::from(ray.o), Vec3A::from(ray.d), 0.0, ray.t_max);
        let mut best = Hit {
            t: ray.t_max,
            prim: u32::MAX,
            b1: 0.0,
            b2: 0.0,
        };
        let mut rh = obvhs::ray::RayHit::none();
        bvh.ray_traverse(oray, &mut rh, |r, id| {
            let t_max = r.tmax.min(best.t);
            match &self.prims[id] {
                Prim::Tri { p, .. } => match tr.intersect(p, t_max) {
                    Some((t, b1, b2)) => {
                        best = Hit {
                            t,
                            prim: id as u32,
                            b1,
                            b2,
                        };
                        t
                    }
                    None => f32::INFINITY,
                },
                prim => match self.analytic(prim, ray, t_max) {
                    Some(t) => {
                        best = Hit {
                            t,
                            prim: id as u32,
                            b1: 0.0,
                            b2: 0.0,
                        };
                        t
                    }
                    None => f32::INFINITY,
                },
            }
        });
        (best.prim != u32::MAX).then_some(best)
    }

    /// Whether anything blocks the ray before `ray.t_max`.
    #[inline]
    pub fn occluded(&self, ray: &Ray) -> bool {
        let Some(bvh) = self.bvh.as_ref() else {
            return false;
        };
        let tr = TriRay::new(ray);
        let oray = obvhs::ray::Ray::new(Vec3A::from(ray.o), Vec3A::from(ray.d), 0.0, ray.t_max);
        !bvh.ray_traverse_miss(oray, |_, id| {
            let hit = match &self.prims[id] {
                Prim::Tri { p, .. } => tr.intersect(p, ray.t_max).is_some(),
                prim => self.analytic(prim, ray, ray.t_max).is_some(),
            };
            if hit {
                0.0
            } else {
                f32::INFINITY
            }
        })
    }

    #[inline]
    fn analytic(&self, prim: &Prim, ray: &Ray, t_max: f32) -> Option<f32> {
        let r = Ray { t_max, ..*ray };
        match prim {
            Prim::Sphere(i) => self.spheres[*i as usize].intersect(&r),
            Prim::Disk(i) => self.disks[*i as usize].intersect(&r),
            Prim::Tri { .. } => None,
        }
    }

    /// Bytes held by the BVH and the primitive array.
    pub fn memory_bytes(&self) -> usize {
        let bvh = self.bvh.as_ref().map_or(0, |b| {
            b.nodes.len() * std::mem::size_of_val(&b.nodes[0]) + b.primitive_indices.len() * 4
        });
        bvh + self.prims.len() * std::mem::size_of::<Prim>()
    }
}

fn prim_aabb(p: &Prim, spheres: &[Sphere], disks: &[Disk]) -> Aabb {
    match p {
        Prim::Tri { p, .. } => {
            let mut b = Aabb::from_point(p[0].into());
            b.extend(p[1].into());
            b.extend(p[2].into());
            b
        }
        Prim::Sphere(i) => {
            let s = &spheres[*i as usize];
            let r = Vec3A::splat(s.radius);
            Aabb::new(Vec3A::from(s.center) - r, Vec3A::from(s.center) + r)
        }
        Prim::Disk(i) => {
            let d = &disks[*i as usize];
            let m = d.to_world.matrix3;
            // Half-extent of an ellipse along each axis: |row of [X Y]|.
            let ext = Vec3A::new(
                Vec3::new(m.x_axis.x, m.y_axis.x, 0.0).length(),
                Vec3::new(m.x_axis.y, m.y_axis.y, 0.0).length(),
                Vec3::new(m.x_axis.z, m.y_axis.z, 0.0).length(),
            );
            let c = d.to_world.translation;
            Aabb::new(c - ext, c + ext)
        }
    }
}
