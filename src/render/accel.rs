//! The acceleration structure, with closest-hit and shadow (any-hit)
//! queries over every primitive — triangles and the analytic spheres and
//! disks.
//!
//! A scene of a few dozen triangles (a Cornell box) is not worth a tree: its
//! triangles are tested eight at a time straight from a structure-of-arrays
//! list (`Flat`). Larger scenes get one obvhs CWBVH, with primitives stored
//! in BVH order and triangle vertices inline, so a leaf test touches one
//! cache line per triangle and no index table. Both use the same watertight
//! test (Woop et al. 2013), so they find the same hits.

use super::geometry::Ray;
use super::shape::{Disk, Sphere, TriRay};
use glam::{Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::CwBvh;
use obvhs::BvhBuildParams;
use wide::f32x8;

/// Scenes with at most this many triangles (and few analytic shapes) are
/// tested as a flat list.
pub const FLAT_MAX_TRIANGLES: usize = 64;
const FLAT_MAX_ANALYTIC: usize = 4;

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
    index: Index,
    pub prims: Vec<Prim>,
    pub spheres: Vec<Sphere>,
    pub disks: Vec<Disk>,
}

enum Index {
    Empty,
    Flat(Flat),
    Bvh(CwBvh),
}

/// Eight triangles, structure of arrays: `v[vertex][axis]`.
#[derive(Clone, Copy)]
struct TriChunk {
    v: [[f32x8; 3]; 3],
}

/// What one chunk test found, per lane.
struct LaneHits {
    /// Lanes hit with 0 < t < t_max.
    hits: u32,
    /// Lanes with an edge function exactly zero, left to the scalar test.
    on_edge: u32,
    t: [f32; 8],
    b1: [f32; 8],
    b2: [f32; 8],
}

impl TriChunk {
    /// The watertight test of [`TriRay::intersect`], eight lanes at once,
    /// with the same arithmetic.
    #[inline(always)]
    fn test(&self, tr: &TriRay, t_max: f32) -> LaneHits {
        let [kx, ky, kz] = tr.k;
        let (ox, oy, oz) = (
            f32x8::splat(tr.o[kx]),
            f32x8::splat(tr.o[ky]),
            f32x8::splat(tr.o[kz]),
        );
        let (sx, sy, sz) = (
            f32x8::splat(tr.s.x),
            f32x8::splat(tr.s.y),
            f32x8::splat(tr.s.z),
        );
        let rel = |v: &[f32x8; 3]| {
            let (x, y, z) = (v[kx] - ox, v[ky] - oy, v[kz] - oz);
            (x - sx * z, y - sy * z, sz * z)
        };
        let (ax, ay, az) = rel(&self.v[0]);
        let (bx, by, bz) = rel(&self.v[1]);
        let (cx, cy, cz) = rel(&self.v[2]);
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        let zero = f32x8::ZERO;
        let on_edge = u.simd_eq(zero) | v.simd_eq(zero) | w.simd_eq(zero);
        let neg = u.simd_lt(zero) | v.simd_lt(zero) | w.simd_lt(zero);
        let pos = u.simd_gt(zero) | v.simd_gt(zero) | w.simd_gt(zero);
        let outside = neg & pos;
        let edge_bits = on_edge.to_bitmask() & !outside.to_bitmask();
        // All three edge functions nonzero and of one sign (so det ≠ 0).
        let inside = !outside & !on_edge;
        let mut out = LaneHits {
            hits: 0,
            on_edge: edge_bits,
            t: [0.0; 8],
            b1: [0.0; 8],
            b2: [0.0; 8],
        };
        // Most chunks hold no triangle the ray passes through: stop before
        // the division and the error bound.
        if inside.to_bitmask() == 0 {
            return out;
        }
        let det = u + v + w;
        let t = (u * az + v * bz + w * cz) / det;
        let dt = crate::render::shape::delta_t(
            ax.abs().max(bx.abs()).max(cx.abs()),
            ay.abs().max(by.abs()).max(cy.abs()),
            az.abs().max(bz.abs()).max(cz.abs()),
            u.abs().max(v.abs()).max(w.abs()),
            det.abs(),
        );
        let ok = inside & t.simd_gt(dt) & t.simd_lt(f32x8::splat(t_max));
        out.hits = ok.to_bitmask();
        if out.hits != 0 {
            out.t = t.to_array();
            out.b1 = (v / det).to_array();
            out.b2 = (w / det).to_array();
        }
        out
    }
}

/// All triangles in chunks of eight (the last padded by repeating a
/// triangle), and the analytic primitives.
struct Flat {
    chunks: Vec<TriChunk>,
    /// Prim index of each lane.
    lanes: Vec<u32>,
    analytic: Vec<u32>,
}

impl Flat {
    fn new(prims: &[Prim]) -> Self {
        let tris: Vec<(u32, [Vec3; 3])> = prims
            .iter()
            .enumerate()
            .filter_map(|(i, p)| match p {
                Prim::Tri { p, .. } => Some((i as u32, *p)),
                _ => None,
            })
            .collect();
        let analytic = prims
            .iter()
            .enumerate()
            .filter(|(_, p)| !matches!(p, Prim::Tri { .. }))
            .map(|(i, _)| i as u32)
            .collect();
        let mut chunks = Vec::new();
        let mut lanes = Vec::new();
        for group in tris.chunks(8) {
            let mut arr = [[[0.0f32; 8]; 3]; 3];
            for l in 0..8 {
                let (i, p) = group[l.min(group.len() - 1)];
                lanes.push(i);
                for (vtx, q) in p.iter().enumerate() {
                    arr[vtx][0][l] = q.x;
                    arr[vtx][1][l] = q.y;
                    arr[vtx][2][l] = q.z;
                }
            }
            chunks.push(TriChunk {
                v: arr.map(|vtx| vtx.map(f32x8::from)),
            });
        }
        Flat {
            chunks,
            lanes,
            analytic,
        }
    }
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
                index: Index::Empty,
                prims,
                spheres,
                disks,
            };
        }
        let tris = prims
            .iter()
            .filter(|p| matches!(p, Prim::Tri { .. }))
            .count();
        if tris <= FLAT_MAX_TRIANGLES && prims.len() - tris <= FLAT_MAX_ANALYTIC {
            let flat = Flat::new(&prims);
            return Accel {
                index: Index::Flat(flat),
                prims,
                spheres,
                disks,
            };
        }
        let boxes: Vec<Bounded> = prims
            .iter()
            .map(|p| Bounded(padded(prim_aabb(p, &spheres, &disks))))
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
            index: Index::Bvh(bvh),
            prims: ordered,
            spheres,
            disks,
        }
    }

    /// The closest hit along the ray, if any.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        let bvh = match &self.index {
            Index::Empty => return None,
            Index::Flat(f) => return self.flat_intersect(f, ray),
            Index::Bvh(b) => b,
        };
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

    /// Whether anything but primitive `skip` (an index into the list the
    /// accel was built from) blocks the ray before `ray.t_max`.
    ///
    /// A shadow ray aimed at a point on an emitter skips that emitter's
    /// primitive: the segment meets it only at its end (it is convex, and
    /// the point faces the ray), and testing it anyway lets the rounding of
    /// the hit's t near the segment's end report the light as its own
    /// occluder — most for spheres far from the point, whose t loses digits
    /// to cancellation.
    #[inline]
    pub fn occluded(&self, ray: &Ray, skip: Option<u32>) -> bool {
        let bvh = match &self.index {
            Index::Empty => return false,
            Index::Flat(f) => return self.flat_occluded(f, ray, skip),
            Index::Bvh(b) => b,
        };
        let tr = TriRay::new(ray);
        let oray = obvhs::ray::Ray::new(Vec3A::from(ray.o), Vec3A::from(ray.d), 0.0, ray.t_max);
        !bvh.ray_traverse_miss(oray, |_, id| {
            if skip == Some(bvh.primitive_indices[id]) {
                return f32::INFINITY;
            }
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

    /// Bytes held by the index and the primitive array.
    pub fn memory_bytes(&self) -> usize {
        let index = match &self.index {
            Index::Empty => 0,
            Index::Flat(f) => f.chunks.len() * std::mem::size_of::<TriChunk>() + f.lanes.len() * 4,
            Index::Bvh(b) => {
                b.nodes.len() * std::mem::size_of_val(&b.nodes[0]) + b.primitive_indices.len() * 4
            }
        };
        index + self.prims.len() * std::mem::size_of::<Prim>()
    }

    /// Whether the scene is small enough to be tested as a flat list.
    pub fn is_flat(&self) -> bool {
        matches!(self.index, Index::Flat(_))
    }

    #[inline]
    fn flat_intersect(&self, f: &Flat, ray: &Ray) -> Option<Hit> {
        let tr = TriRay::new(ray);
        let mut best = Hit {
            t: ray.t_max,
            prim: u32::MAX,
            b1: 0.0,
            b2: 0.0,
        };
        for (ci, chunk) in f.chunks.iter().enumerate() {
            let lanes = chunk.test(&tr, best.t);
            let mut hits = lanes.hits;
            while hits != 0 {
                let l = hits.trailing_zeros() as usize;
                hits &= hits - 1;
                if lanes.t[l] < best.t {
                    best = Hit {
                        t: lanes.t[l],
                        prim: f.lanes[ci * 8 + l],
                        b1: lanes.b1[l],
                        b2: lanes.b2[l],
                    };
                }
            }
            // Exactly on an edge in f32: the scalar test decides in f64.
            let mut edge = lanes.on_edge;
            while edge != 0 {
                let l = edge.trailing_zeros() as usize;
                edge &= edge - 1;
                let prim = f.lanes[ci * 8 + l];
                if let Prim::Tri { p, .. } = &self.prims[prim as usize] {
                    if let Some((t, b1, b2)) = tr.intersect(p, best.t) {
                        best = Hit { t, prim, b1, b2 };
                    }
                }
            }
        }
        for &i in &f.analytic {
            if let Some(t) = self.analytic(&self.prims[i as usize], ray, best.t) {
                best = Hit {
                    t,
                    prim: i,
                    b1: 0.0,
                    b2: 0.0,
                };
            }
        }
        (best.prim != u32::MAX).then_some(best)
    }

    #[inline]
    fn flat_occluded(&self, f: &Flat, ray: &Ray, skip: Option<u32>) -> bool {
        let tr = TriRay::new(ray);
        // Lanes of the skipped primitive (padding repeats a triangle, so it
        // may fill several), found only when a chunk reports a hit.
        let skipped = |ci: usize, mut bits: u32| {
            let mut keep = bits;
            while bits != 0 {
                let l = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if skip == Some(f.lanes[ci * 8 + l]) {
                    keep &= !(1 << l);
                }
            }
            keep
        };
        for (ci, chunk) in f.chunks.iter().enumerate() {
            let lanes = chunk.test(&tr, ray.t_max);
            if lanes.hits != 0 && skipped(ci, lanes.hits) != 0 {
                return true;
            }
            let mut edge = skipped(ci, lanes.on_edge);
            while edge != 0 {
                let l = edge.trailing_zeros() as usize;
                edge &= edge - 1;
                if let Prim::Tri { p, .. } = &self.prims[f.lanes[ci * 8 + l] as usize] {
                    if tr.intersect(p, ray.t_max).is_some() {
                        return true;
                    }
                }
            }
        }
        f.analytic.iter().any(|&i| {
            skip != Some(i)
                && self
                    .analytic(&self.prims[i as usize], ray, ray.t_max)
                    .is_some()
        })
    }
}

/// The box grown by a few ulps of its coordinates: obvhs' slab test is not
/// conservative, and a ray through a shared edge or vertex must not be culled
/// by the rounding of a box exactly through it.
fn padded(b: Aabb) -> Aabb {
    let m = b.min.abs().max(b.max.abs()).max_element();
    let pad = Vec3A::splat(m * 1e-6 + f32::MIN_POSITIVE);
    Aabb::new(b.min - pad, b.max + pad)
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
