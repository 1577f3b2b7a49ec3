//! The render-ready scene: immutable after it is built, shared by `Arc`
//! between the threads of a render.

use super::accel::{Accel, Hit, PrimRef};
use super::camera::Camera;
use super::geometry::spawn_origin;
use super::geometry::{affine_error, barycentric_error, gamma, Ray};
use super::light::{LightSample, Lights};
use super::material::{AlphaMode, Bsdf, Lambert, Material, TexRef};
use super::texture::{Encoding, Texture};
use glam::{Vec2, Vec3, Vec4};

/// What the surface at a hit belongs to.
#[derive(Clone, Debug)]
pub struct Shape {
    pub material: Option<u32>,
    /// Index of the light this shape is, if it emits.
    pub light: Option<u32>,
    pub emission: Vec3,
    /// The emissive texture (sRGB) that multiplies `emission`, if any.
    pub emission_texture: Option<TexRef>,
    /// What each vertex of its triangles holds in [`Scene::uvs`] from the
    /// index a triangle gives: `uv_sets` texture-coordinate sets, then,
    /// with `tangents`, the tangent (xyz, w the bitangent's sign) as two
    /// more entries.
    pub uv_sets: u8,
    pub tangents: bool,
}

impl Shape {
    /// A shape with no per-vertex texture data.
    pub fn new(material: Option<u32>, light: Option<u32>, emission: Vec3) -> Self {
        Shape {
            material,
            light,
            emission,
            emission_texture: None,
            uv_sets: 0,
            tangents: false,
        }
    }
}

/// Per-triangle data needed only after a hit.
#[derive(Clone, Copy, Debug)]
pub struct TriInfo {
    pub shape: u32,
    /// Indices into [`Scene::normals`] of its vertex normals, when the mesh
    /// has them.
    pub normals: Option<[u32; 3]>,
    /// Indices into [`Scene::uvs`] of its vertices' texture data (see
    /// [`Shape::uv_sets`]), when the mesh has any (only meshes with a
    /// textured material keep them).
    pub uvs: Option<[u32; 3]>,
}

pub struct Scene {
    pub camera: Camera,
    pub materials: Vec<Material>,
    pub shapes: Vec<Shape>,
    pub tris: Vec<TriInfo>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    /// Image textures, referred to by the materials (textures of one
    /// glTF file share their decoded images).
    pub textures: Vec<Texture>,
    /// Whether any material is masked or blended: only then do ray
    /// queries look at what they hit before taking it.
    pub cutouts: bool,
    /// What the scene's files hold that is not modelled (see
    /// [`crate::render::warnings`]).
    pub warnings: Vec<String>,
    /// Shape of each sphere and disk, by their index in the accel.
    pub sphere_shape: Vec<u32>,
    pub disk_shape: Vec<u32>,
    pub accel: Accel,
    pub lights: Lights,
    /// Centre and radius of the bounding sphere of the geometry.
    pub bounds_center: Vec3,
    pub bounds_radius: f32,
}

/// The surface point a ray hit.
#[derive(Clone, Copy, Debug)]
pub struct Interaction {
    pub p: Vec3,
    /// Bound on the absolute error of `p`, per component.
    pub p_err: Vec3,
    /// Unit geometric normal on the front side (the side that emits and, for
    /// one-sided materials, reflects).
    pub ng: Vec3,
    /// Unit shading normal, on the same side as `ng`.
    pub ns: Vec3,
    /// The triangle hit (u32::MAX for a sphere or a disk) and the
    /// barycentrics of its second and third vertex, from which texture
    /// coordinates are interpolated when a material asks.
    pub tri: u32,
    pub bary: Vec2,
    /// The primitive hit: its index in the list the accel was built from.
    pub prim: u32,
    pub shape: u32,
    pub t: f32,
}

impl Scene {
    /// The closest hit along the ray. In a scene with masked or blended
    /// materials, a hit the material cuts out is no hit: the ray goes on
    /// past it.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Interaction> {
        let hit = self.accel.intersect(ray)?;
        let it = self.interaction(ray, &hit);
        if !self.cutouts {
            return Some(it);
        }
        self.intersect_past_cutouts(ray, it)
    }

    /// Whether anything but primitive `skip` blocks the ray (see
    /// [`Accel::occluded`]); a surface cut out where the ray meets it
    /// does not.
    #[inline]
    pub fn occluded(&self, ray: &Ray, skip: Option<u32>) -> bool {
        if !self.cutouts {
            return self.accel.occluded(ray, skip);
        }
        self.occluded_past_cutouts(ray, skip)
    }

    /// The most surfaces a ray passes through before it is taken to be
    /// stuck (an offset that fails to move it on): far more than any
    /// model layers cards.
    const MAX_CUTOUTS: u32 = 4096;

    #[inline(never)]
    fn intersect_past_cutouts(&self, ray: &Ray, mut it: Interaction) -> Option<Interaction> {
        let mut r = *ray;
        let mut t0 = 0.0f32;
        for _ in 0..Self::MAX_CUTOUTS {
            if self.solid(&r, &it) {
                it.t += t0;
                return Some(it);
            }
            let (next, dt) = self.past(&r, &it);
            t0 += dt;
            r = next;
            let hit = self.accel.intersect(&r)?;
            it = self.interaction(&r, &hit);
        }
        None
    }

    #[inline(never)]
    fn occluded_past_cutouts(&self, ray: &Ray, skip: Option<u32>) -> bool {
        let mut r = *ray;
        for _ in 0..Self::MAX_CUTOUTS {
            let Some(hit) = self.accel.intersect(&r) else {
                return false;
            };
            let it = self.interaction(&r, &hit);
            if Some(hit.prim) != skip && self.solid(&r, &it) {
                return true;
            }
            r = self.past(&r, &it).0;
        }
        false
    }

    /// The rest of `r` beyond the surface at `it`, and how far along `r`
    /// it starts.
    #[inline]
    fn past(&self, r: &Ray, it: &Interaction) -> (Ray, f32) {
        let o = spawn_origin(it.p, it.p_err, it.ng, r.d);
        let dt = (o - r.o).dot(r.d) / r.d.length_squared();
        (
            Ray {
                o,
                d: r.d,
                t_max: r.t_max - dt,
            },
            dt,
        )
    }

    /// Whether the ray `r` really hits the surface at `it`: always for an
    /// opaque material; where α ≥ cutoff for a masked one; with
    /// probability α for a blended one, decided by a hash of the ray and
    /// the triangle (uniform over the rays of a render, deterministic).
    #[inline]
    fn solid(&self, r: &Ray, it: &Interaction) -> bool {
        let Some(id) = self.shapes[it.shape as usize].material else {
            return true;
        };
        let m = &self.materials[id as usize];
        match m.alpha_mode {
            AlphaMode::Opaque => true,
            AlphaMode::Mask { cutoff } => self.coverage(m, it.shape, it.tri, it.bary) >= cutoff,
            AlphaMode::Blend => {
                let a = self.coverage(m, it.shape, it.tri, it.bary);
                a >= 1.0 || (a > 0.0 && hash_unit(r, it.tri) < a)
            }
        }
    }

    /// α at a point of a triangle: the base colour's alpha × its
    /// texture's.
    #[inline]
    fn coverage(&self, m: &Material, shape: u32, tri: u32, bary: Vec2) -> f32 {
        match &m.texture {
            Some(t) => m.alpha * self.lookup_at(t, shape, tri, bary, Encoding::Srgb).w,
            None => m.alpha,
        }
    }

    fn interaction(&self, ray: &Ray, hit: &Hit) -> Interaction {
        match self.accel.prim(hit.prim) {
            PrimRef::Tri { p, tri } => {
                let p = &p;
                let info = &self.tris[tri as usize];
                let b0 = 1.0 - hit.b1 - hit.b2;
                // The point from barycentrics is more accurate than o + t·d.
                let pos = p[0] * b0 + p[1] * hit.b1 + p[2] * hit.b2;
                let ng = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or(Vec3::Z);
                let ns = match info.normals {
                    Some(ix) => {
                        let n = self.normals[ix[0] as usize] * b0
                            + self.normals[ix[1] as usize] * hit.b1
                            + self.normals[ix[2] as usize] * hit.b2;
                        let n = n.normalize_or(ng);
                        if n.dot(ng) < 0.0 {
                            -n
                        } else {
                            n
                        }
                    }
                    None => ng,
                };
                Interaction {
                    p: pos,
                    p_err: barycentric_error(p, b0, hit.b1, hit.b2),
                    ng,
                    ns,
                    tri,
                    bary: Vec2::new(hit.b1, hit.b2),
                    prim: hit.prim,
                    shape: info.shape,
                    t: hit.t,
                }
            }
            PrimRef::Sphere(i) => {
                let s = &self.accel.spheres[i as usize];
                let (pos, n) = s.surface(ray.at(hit.t));
                let n = if s.flip { -n } else { n };
                Interaction {
                    p: pos,
                    p_err: (s.center.abs() + (pos - s.center).abs()) * gamma(5),
                    ng: n,
                    ns: n,
                    tri: u32::MAX,
                    bary: Vec2::ZERO,
                    prim: hit.prim,
                    shape: self.sphere_shape[i as usize],
                    t: hit.t,
                }
            }
            PrimRef::Disk(i) => {
                let d = &self.accel.disks[i as usize];
                let (pos, local) = d.project(ray.at(hit.t));
                Interaction {
                    p: pos,
                    p_err: affine_error(&d.to_world, local),
                    ng: d.n,
                    ns: d.n,
                    tri: u32::MAX,
                    bary: Vec2::ZERO,
                    prim: hit.prim,
                    shape: self.disk_shape[i as usize],
                    t: hit.t,
                }
            }
        }
    }

    /// Texture coordinates of set `set` at a point of triangle `tri`
    /// (zero where the mesh has none).
    #[inline]
    pub fn uv_at(&self, shape: u32, tri: u32, bary: Vec2, set: u8) -> Vec2 {
        let Some(ix) = self.tris.get(tri as usize).and_then(|t| t.uvs) else {
            return Vec2::ZERO;
        };
        let sh = &self.shapes[shape as usize];
        let s = (set as usize).min(sh.uv_sets.max(1) as usize - 1);
        let b0 = 1.0 - bary.x - bary.y;
        self.uvs[ix[0] as usize + s] * b0
            + self.uvs[ix[1] as usize + s] * bary.x
            + self.uvs[ix[2] as usize + s] * bary.y
    }

    /// The texture `t` refers to, looked up at a point of a triangle.
    #[inline]
    fn lookup_at(&self, t: &TexRef, shape: u32, tri: u32, bary: Vec2, enc: Encoding) -> Vec4 {
        let uv = self.uv_at(shape, tri, bary, t.set);
        let uv = t.transform.map_or(uv, |x| x.apply(uv));
        self.textures[t.texture as usize].lookup(uv, enc)
    }

    /// The texture `t` refers to, at the hit `it`.
    #[inline]
    pub fn lookup(&self, t: &TexRef, it: &Interaction, enc: Encoding) -> Vec4 {
        self.lookup_at(t, it.shape, it.tri, it.bary, enc)
    }

    /// The BSDF of material `id` at the hit `it`, its textures looked up:
    /// the one place a texture meets a material.
    #[inline]
    pub fn bsdf_at(&self, id: u32, it: &Interaction) -> Bsdf {
        let m = &self.materials[id as usize];
        if m.is_plain() {
            return m.bsdf;
        }
        let colour = m
            .texture
            .map(|t| self.lookup(&t, it, Encoding::Srgb).truncate());
        let mr = m
            .metal_rough
            .map(|(t, ..)| self.lookup(&t, it, Encoding::Linear).truncate());
        m.bsdf(colour, mr)
    }

    /// The shading normal of material `id` at the hit `it`: its normal
    /// map's, where it has one, else `it.ns`. The map's texel (linear, ×2
    /// − 1, x and y × scale) is a direction in the frame of the tangent,
    /// the bitangent (n × t × w) and the interpolated normal; the tangent
    /// is the mesh's (from the file or MikkTSpace), or, where a vertex has
    /// none, the triangle's ∂p/∂u.
    #[inline]
    pub fn shading_normal(&self, id: u32, it: &Interaction) -> Vec3 {
        let m = &self.materials[id as usize];
        let Some((t, scale)) = &m.normal else {
            return it.ns;
        };
        let Some(tangent) = self.tangent_at(it, t.set) else {
            return it.ns;
        };
        let c = self.lookup(t, it, Encoding::Linear);
        let local = Vec3::new(
            (2.0 * c.x - 1.0) * scale,
            (2.0 * c.y - 1.0) * scale,
            2.0 * c.z - 1.0,
        );
        let n = it.ns;
        let tv = (tangent.truncate() - n * n.dot(tangent.truncate())).normalize_or_zero();
        if tv == Vec3::ZERO {
            return it.ns;
        }
        let b = n.cross(tv) * if tangent.w < 0.0 { -1.0 } else { 1.0 };
        let ns = (tv * local.x + b * local.y + n * local.z).normalize_or(n);
        // A map cannot turn the shading normal to the geometry's back.
        if ns.dot(it.ng) <= 0.0 {
            it.ns
        } else {
            ns
        }
    }

    /// The tangent (xyz, w the bitangent's sign) at the hit, on the side
    /// of the shading normal: interpolated from the vertices', or the
    /// triangle's ∂p/∂u in uv set `set`.
    fn tangent_at(&self, it: &Interaction, set: u8) -> Option<Vec4> {
        let info = self.tris.get(it.tri as usize)?;
        let ix = info.uvs?;
        let sh = &self.shapes[it.shape as usize];
        // The interpolated normal was flipped to the front of the
        // geometry; the frame flips with it.
        let flip = |t: Vec4| -> Vec4 {
            match info.normals {
                Some(nx) => {
                    let n = self.normals[nx[0] as usize];
                    if n.dot(it.ng) < 0.0 {
                        Vec4::new(t.x, t.y, t.z, -t.w)
                    } else {
                        t
                    }
                }
                None => t,
            }
        };
        if sh.tangents {
            let b0 = 1.0 - it.bary.x - it.bary.y;
            let k = sh.uv_sets as usize;
            let get = |i: u32| {
                let (a, b) = (self.uvs[i as usize + k], self.uvs[i as usize + k + 1]);
                Vec4::new(a.x, a.y, b.x, b.y)
            };
            let t = get(ix[0]) * b0 + get(ix[1]) * it.bary.x + get(ix[2]) * it.bary.y;
            if t.truncate().length_squared() > 0.0 {
                return Some(flip(Vec4::new(t.x, t.y, t.z, get(ix[0]).w)));
            }
        }
        // ∂p/∂u from the triangle's positions and uvs.
        let s = (set as usize).min(sh.uv_sets.max(1) as usize - 1);
        let uv = ix.map(|i| self.uvs[i as usize + s]);
        let PrimRef::Tri { p, .. } = self.accel.prim(it.prim) else {
            return None;
        };
        let (d1, d2) = (uv[1] - uv[0], uv[2] - uv[0]);
        let det = d1.x * d2.y - d1.y * d2.x;
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
        let dpdu = (e1 * d2.y - e2 * d1.y) / det;
        let dpdv = (e2 * d1.x - e1 * d2.x) / det;
        // The sign of the bitangent, which points up the image (where
        // glTF's v shrinks), relative to n × t.
        let w = if it.ng.cross(dpdu).dot(dpdv) > 0.0 {
            -1.0
        } else {
            1.0
        };
        Some(Vec4::new(dpdu.x, dpdu.y, dpdu.z, w))
    }

    /// The radiance a shape emits at a point of triangle `tri` (`bary`):
    /// its emission × its emissive texture, × the coverage α of a masked
    /// or blended material (0 where a mask cuts it out; α where a blend
    /// keeps the surface with probability α).
    #[inline]
    pub fn emitted_at(&self, shape: u32, tri: u32, bary: Vec2) -> Vec3 {
        let sh = &self.shapes[shape as usize];
        let mut le = sh.emission;
        if let Some(t) = &sh.emission_texture {
            le *= self
                .lookup_at(t, shape, tri, bary, Encoding::Srgb)
                .truncate();
        }
        if let Some(id) = sh.material {
            let m = &self.materials[id as usize];
            match m.alpha_mode {
                AlphaMode::Opaque => {}
                AlphaMode::Mask { cutoff } => {
                    if self.coverage(m, shape, tri, bary) < cutoff {
                        return Vec3::ZERO;
                    }
                }
                AlphaMode::Blend => le *= self.coverage(m, shape, tri, bary).clamp(0.0, 1.0),
            }
        }
        le
    }

    /// The radiance a light sample carries: its own, or for an emitter
    /// that varies over its surface, [`Scene::emitted_at`] the point.
    #[inline]
    pub fn light_radiance(&self, ls: &LightSample) -> Vec3 {
        if let (Some((shape, bary)), Some(prim)) = (ls.varying, ls.prim) {
            if let Some(tri) = self.accel.tri_id(prim) {
                return self.emitted_at(shape, tri, bary);
            }
        }
        ls.li
    }

    /// The radiance emitted at the hit `it` towards a ray that found it
    /// (which a masked or blended surface has already let through or
    /// not): the shape's emission × its emissive texture.
    #[inline]
    pub fn emitted(&self, it: &Interaction) -> Vec3 {
        let sh = &self.shapes[it.shape as usize];
        match &sh.emission_texture {
            None => sh.emission,
            Some(t) => sh.emission * self.lookup(t, it, Encoding::Srgb).truncate(),
        }
    }

    /// The Lambertian BSDF of material `id` in a scene whose materials are
    /// all Lambertian (black for any other, which such a scene has none of).
    #[inline(always)]
    pub fn lambert_at(&self, id: u32, it: &Interaction) -> Lambert {
        match self.bsdf_at(id, it) {
            Bsdf::Lambert(l) => l,
            _ => Lambert { albedo: Vec3::ZERO },
        }
    }

    /// Approximate bytes of scene data held for rendering.
    pub fn memory_bytes(&self) -> usize {
        self.accel.memory_bytes()
            + self.tris.len() * std::mem::size_of::<TriInfo>()
            + self.normals.len() * std::mem::size_of::<Vec3>()
            + self.uvs.len() * std::mem::size_of::<Vec2>()
            + self.texture_bytes()
    }

    /// Bytes of the textures' images, each shared image counted once.
    pub fn texture_bytes(&self) -> usize {
        let mut seen = std::collections::HashSet::new();
        self.textures
            .iter()
            .filter(|t| seen.insert(std::sync::Arc::as_ptr(&t.image)))
            .map(Texture::memory_bytes)
            .sum()
    }

    pub fn triangle_count(&self) -> usize {
        self.tris.len()
    }
}

/// A number in [0, 1) from the ray and the triangle it meets: the
/// stochastic test of a blended surface.
#[inline]
fn hash_unit(r: &Ray, tri: u32) -> f32 {
    let mut h: u64 = 0x9e37_79b9_7f4a_7c15 ^ tri as u64;
    for w in [r.o.x, r.o.y, r.o.z, r.d.x, r.d.y, r.d.z] {
        h ^= w.to_bits() as u64;
        h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h ^= h >> 31;
    }
    h = h.wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^= h >> 29;
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}
