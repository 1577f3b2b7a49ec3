//! The render-ready scene: immutable after it is built, shared by `Arc`
//! between the threads of a render.

use super::accel::{Accel, Hit, PrimRef};
use super::camera::Camera;
use super::geometry::{affine_error, barycentric_error, gamma, Ray};
use super::light::Lights;
use super::material::{Bsdf, Lambert, Material};
use super::texture::Texture;
use glam::{Vec2, Vec3};

/// What the surface at a hit belongs to.
#[derive(Clone, Debug)]
pub struct Shape {
    pub material: Option<u32>,
    /// Index of the light this shape is, if it emits.
    pub light: Option<u32>,
    pub emission: Vec3,
}

/// Per-triangle data needed only after a hit.
#[derive(Clone, Copy, Debug)]
pub struct TriInfo {
    pub shape: u32,
    /// Indices into [`Scene::normals`] of its vertex normals, when the mesh
    /// has them.
    pub normals: Option<[u32; 3]>,
    /// Indices into [`Scene::uvs`] of its texture coordinates, when the
    /// mesh has them (only meshes with a textured material keep them).
    pub uvs: Option<[u32; 3]>,
}

pub struct Scene {
    pub camera: Camera,
    pub materials: Vec<Material>,
    pub shapes: Vec<Shape>,
    pub tris: Vec<TriInfo>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    /// Image textures, referred to by the materials.
    pub textures: Vec<Texture>,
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
    /// Texture coordinates (zero where the surface has none).
    pub uv: Vec2,
    pub shape: u32,
    pub t: f32,
}

impl Scene {
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<Interaction> {
        let hit = self.accel.intersect(ray)?;
        Some(self.interaction(ray, &hit))
    }

    /// Whether anything but primitive `skip` blocks the ray (see
    /// [`Accel::occluded`]).
    #[inline]
    pub fn occluded(&self, ray: &Ray, skip: Option<u32>) -> bool {
        self.accel.occluded(ray, skip)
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
                let uv = match info.uvs {
                    Some(ix) => {
                        self.uvs[ix[0] as usize] * b0
                            + self.uvs[ix[1] as usize] * hit.b1
                            + self.uvs[ix[2] as usize] * hit.b2
                    }
                    None => Vec2::ZERO,
                };
                Interaction {
                    p: pos,
                    p_err: barycentric_error(p, b0, hit.b1, hit.b2),
                    ng,
                    ns,
                    uv,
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
                    uv: Vec2::ZERO,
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
                    uv: Vec2::ZERO,
                    shape: self.disk_shape[i as usize],
                    t: hit.t,
                }
            }
        }
    }

    /// The BSDF of material `id` at the hit `it`, its texture looked up:
    /// the one place a texture meets a material.
    #[inline]
    pub fn bsdf_at(&self, id: u32, it: &Interaction) -> Bsdf {
        let m = &self.materials[id as usize];
        let texel = match m.texture {
            None => Vec3::ONE,
            Some(t) => self.textures[t as usize].lookup(it.uv),
        };
        m.bsdf(texel)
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
            + self
                .textures
                .iter()
                .map(Texture::memory_bytes)
                .sum::<usize>()
    }

    pub fn triangle_count(&self) -> usize {
        self.tris.len()
    }
}
