//! From a validated [`SceneDesc`] to a [`render::Scene`]: transforms applied
//! in f64, quads and cubes turned into triangles wound so that their
//! geometric normal is the transformed (inverse-transpose) normal, emitters
//! turned into lights, and the BVH built.

use super::desc::*;
use super::SceneError;
use crate::render::accel::{Accel, Prim};
use crate::render::camera::{Camera, Projection};
use crate::render::light::{Emitter, Light, Lights};
use crate::render::material::{Fresnel, Material, ALPHA_MIN};
use crate::render::scene::{Scene, Shape, TriInfo};
use crate::render::shape::{Disk, Sphere};
use glam::{Affine3A, DMat3, DMat4, DVec3, Vec2, Vec3};

/// Limits on what a scene may ask for.
#[derive(Clone, Debug)]
pub struct BuildLimits {
    pub max_triangles: usize,
}

impl Default for BuildLimits {
    fn default() -> Self {
        BuildLimits {
            max_triangles: 20_000_000,
        }
    }
}

fn v3(v: DVec3) -> Vec3 {
    v.as_vec3()
}

fn rgb(c: Option<Color>) -> Vec3 {
    c.map_or(Vec3::ZERO, |c| DVec3::from_array(c.rgb()).as_vec3())
}

struct Builder {
    prims: Vec<Prim>,
    tris: Vec<TriInfo>,
    normals: Vec<Vec3>,
    spheres: Vec<Sphere>,
    sphere_shape: Vec<u32>,
    disks: Vec<Disk>,
    disk_shape: Vec<u32>,
    shapes: Vec<Shape>,
    lights: Vec<Light>,
    lo: DVec3,
    hi: DVec3,
}

impl Builder {
    fn extend_bounds(&mut self, p: DVec3) {
        self.lo = self.lo.min(p);
        self.hi = self.hi.max(p);
    }

    /// Adds triangles (world space, f64) of shape `shape`; returns the
    /// non-degenerate ones for light sampling. `facing`, when given, is the
    /// normal each triangle's winding must agree with.
    fn add_triangles(
        &mut self,
        shape: u32,
        tris: impl Iterator<Item = ([DVec3; 3], Option<DVec3>, Option<[u32; 3]>)>,
    ) -> Vec<[Vec3; 3]> {
        let mut kept = Vec::new();
        for (mut p, facing, mut normals) in tris {
            let n = (p[1] - p[0]).cross(p[2] - p[0]);
            if let Some(f) = facing {
                if n.dot(f) < 0.0 {
                    p.swap(1, 2);
                    if let Some(ix) = normals.as_mut() {
                        ix.swap(1, 2);
                    }
                }
            }
            for q in p {
                self.extend_bounds(q);
            }
            let pf = p.map(v3);
            // Degenerate in f32 (zero area, repeated vertices): it can never
            // be hit and takes no part in light sampling.
            if (pf[1] - pf[0]).cross(pf[2] - pf[0]).length_squared() == 0.0 {
                continue;
            }
            let tri = self.tris.len() as u32;
            self.tris.push(TriInfo { shape, normals });
            self.prims.push(Prim::Tri { p: pf, tri });
            kept.push(pf);
        }
        kept
    }
}

/// Normal matrix: the inverse transpose of the linear part.
fn normal_matrix(m: &DMat4) -> DMat3 {
    DMat3::from_mat4(*m).inverse().transpose()
}

fn emitter_from_triangles(tris: Vec<[Vec3; 3]>) -> Option<Emitter> {
    let mut cdf = Vec::with_capacity(tris.len());
    let mut acc = 0.0f64;
    for t in &tris {
        acc += 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length() as f64;
        cdf.push(acc as f32);
    }
    let normals = tris
        .iter()
        .map(|t| (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero())
        .collect();
    (acc > 0.0).then_some(Emitter::Triangles {
        tris,
        normals,
        cdf,
        area: acc as f32,
    })
}

/// The number of triangles the scene will be built from (before degenerate
/// ones are dropped): what the triangle limit is checked against.
pub fn triangle_count(desc: &SceneDesc) -> usize {
    desc.shapes
        .iter()
        .map(|s| match s {
            ShapeDesc::Quad(_) => 2,
            ShapeDesc::Cube(_) => 12,
            ShapeDesc::Mesh(m) => m.indices.len(),
            ShapeDesc::Sphere(_) | ShapeDesc::Disk(_) | ShapeDesc::Gltf(_) => 0,
        })
        .sum()
}

fn v3a(c: [f64; 3]) -> Vec3 {
    DVec3::from_array(c).as_vec3()
}

/// The render material of a validated description.
fn material(m: &MaterialDesc) -> Material {
    // α = roughness², kept at least ALPHA_MIN where the lobe is rough.
    let alpha = |r: f64| ((r * r) as f32).max(ALPHA_MIN);
    match m {
        MaterialDesc::Diffuse(DiffuseDesc { albedo }) => Material::Diffuse {
            albedo: rgb(Some(*albedo)),
        },
        MaterialDesc::Conductor(c) => {
            let fresnel = match (c.specular, c.eta, c.k, c.metal) {
                (_, Some(eta), Some(k), _) => Fresnel::Complex {
                    eta: rgb(Some(eta)),
                    k: rgb(Some(k)),
                },
                (_, _, _, Some(metal)) => {
                    let (eta, k) = metal.eta_k();
                    Fresnel::Complex {
                        eta: v3a(eta),
                        k: v3a(k),
                    }
                }
                (Some(s), ..) => Fresnel::Schlick(rgb(Some(s))),
                _ => Fresnel::Schlick(Vec3::ONE),
            };
            Material::Conductor {
                fresnel,
                alpha: if c.roughness == 0.0 {
                    0.0
                } else {
                    alpha(c.roughness)
                },
                two_sided: c.two_sided,
            }
        }
        MaterialDesc::Dielectric(d) => Material::Dielectric { eta: d.ior as f32 },
        MaterialDesc::Principled(p) => Material::Principled {
            base_color: rgb(Some(p.base_color)),
            metallic: p.metallic as f32,
            alpha: alpha(p.roughness),
            two_sided: p.two_sided,
        },
    }
}

/// Builds the render scene. `limits` bounds its size.
pub fn build(desc: &SceneDesc, limits: &BuildLimits) -> Result<Scene, SceneError> {
    desc.validate()?;
    let names: Vec<&String> = desc.materials.keys().collect();
    let materials: Vec<Material> = desc.materials.values().map(material).collect();
    let mut b = Builder {
        prims: Vec::new(),
        tris: Vec::new(),
        normals: Vec::new(),
        spheres: Vec::new(),
        sphere_shape: Vec::new(),
        disks: Vec::new(),
        disk_shape: Vec::new(),
        shapes: Vec::new(),
        lights: Vec::new(),
        lo: DVec3::splat(f64::INFINITY),
        hi: DVec3::splat(f64::NEG_INFINITY),
    };

    // Count triangles before allocating any.
    let total = triangle_count(desc);
    if total > limits.max_triangles {
        return Err(SceneError::too_large(
            "/shapes",
            format!(
                "the scene has {total} triangles, more than the limit of {}",
                limits.max_triangles
            ),
        ));
    }

    for (i, sd) in desc.shapes.iter().enumerate() {
        let path = format!("/shapes/{i}");
        let surface = sd.surface();
        let material = surface
            .material
            .as_ref()
            .map(|n| names.iter().position(|m| *m == n).unwrap() as u32);
        let emission = rgb(surface.emission);
        let shape = i as u32;
        let m = sd.transform(&path)?;
        let nm = normal_matrix(&m);
        let emitter = match sd {
            ShapeDesc::Quad(_) => {
                let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .map(|(x, y)| m.transform_point3(DVec3::new(x, y, 0.0)));
                let f = nm * DVec3::Z;
                let kept = b.add_triangles(
                    shape,
                    [
                        ([c[0], c[1], c[2]], Some(f), None),
                        ([c[0], c[2], c[3]], Some(f), None),
                    ]
                    .into_iter(),
                );
                emitter_from_triangles(kept)
            }
            ShapeDesc::Cube(_) => {
                let mut tris = Vec::with_capacity(12);
                for axis in 0..3 {
                    for sign in [-1.0f64, 1.0] {
                        let mut n = DVec3::ZERO;
                        n[axis] = sign;
                        let (u, v) = (
                            DVec3::from_array(unit((axis + 1) % 3)),
                            DVec3::from_array(unit((axis + 2) % 3)),
                        );
                        let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                            .map(|(x, y)| m.transform_point3(n + u * x + v * y));
                        let f = nm * n;
                        tris.push(([c[0], c[1], c[2]], Some(f), None));
                        tris.push(([c[0], c[2], c[3]], Some(f), None));
                    }
                }
                let kept = b.add_triangles(shape, tris.into_iter());
                emitter_from_triangles(kept)
            }
            ShapeDesc::Mesh(mesh) => {
                let base = b.normals.len() as u32;
                if let Some(normals) = &mesh.normals {
                    b.normals.extend(
                        normals
                            .iter()
                            .map(|n| v3((nm * DVec3::from_array(*n)).normalize_or_zero())),
                    );
                }
                let pos: Vec<DVec3> = mesh
                    .positions
                    .iter()
                    .map(|p| m.transform_point3(DVec3::from_array(*p)))
                    .collect();
                let has_normals = mesh.normals.is_some();
                let kept = b.add_triangles(
                    shape,
                    mesh.indices.iter().map(|t| {
                        let ix = has_normals.then(|| [base + t[0], base + t[1], base + t[2]]);
                        (
                            [pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]],
                            None,
                            ix,
                        )
                    }),
                );
                emitter_from_triangles(kept)
            }
            ShapeDesc::Sphere(s) => {
                let c = DVec3::from_array(s.center);
                b.extend_bounds(c - s.radius);
                b.extend_bounds(c + s.radius);
                let sphere = Sphere {
                    center: v3(c),
                    radius: s.radius as f32,
                    flip: s.flip_normals,
                };
                if sphere.radius.is_nan() || sphere.radius <= 0.0 {
                    return Err(SceneError::invalid(
                        format!("{path}/radius"),
                        "radius is too small for single precision",
                    ));
                }
                b.prims.push(Prim::Sphere(b.spheres.len() as u32));
                b.spheres.push(sphere);
                b.sphere_shape.push(shape);
                Some(Emitter::Sphere(sphere))
            }
            ShapeDesc::Disk(_) => {
                let aff = Affine3A::from_mat4(m.as_mat4());
                let disk = Disk::new(aff);
                if disk.area.is_nan() || disk.area <= 0.0 || !disk.n.is_finite() {
                    return Err(SceneError::invalid(
                        format!("{path}/transform"),
                        "the disk has no area in single precision",
                    ));
                }
                for k in 0..16 {
                    let a = k as f64 / 16.0 * std::f64::consts::TAU;
                    b.extend_bounds(m.transform_point3(DVec3::new(a.cos(), a.sin(), 0.0)));
                }
                b.prims.push(Prim::Disk(b.disks.len() as u32));
                b.disks.push(disk);
                b.disk_shape.push(shape);
                Some(Emitter::Disk(disk))
            }
            ShapeDesc::Gltf(_) => unreachable!("rejected by validate"),
        };
        let light = match emitter {
            Some(emitter) if emission != Vec3::ZERO => {
                b.lights.push(Light::Area {
                    emitter,
                    le: emission,
                });
                Some(b.lights.len() as u32 - 1)
            }
            _ => None,
        };
        b.shapes.push(Shape {
            material,
            light,
            emission: if light.is_some() {
                emission
            } else {
                Vec3::ZERO
            },
        });
    }

    for l in &desc.lights {
        b.lights.push(match l {
            LightDesc::Point(PointLightDesc {
                position,
                intensity,
            }) => Light::Point {
                p: v3(DVec3::from_array(*position)),
                intensity: rgb(Some(*intensity)),
            },
            LightDesc::Environment(EnvironmentDesc { radiance }) => Light::Environment {
                radiance: rgb(Some(*radiance)),
            },
        });
    }

    let (center, radius) = if b.lo.x <= b.hi.x {
        let c = 0.5 * (b.lo + b.hi);
        (v3(c), (0.5 * (b.hi - b.lo).length()) as f32)
    } else {
        (Vec3::ZERO, 1.0)
    };

    let cam = &desc.camera;
    let [w, h] = cam.resolution;
    let projection = match cam.kind {
        CameraType::Perspective => Projection::Perspective {
            tan_half: (cam.fov.unwrap().to_radians() * 0.5).tan() as f32,
        },
        CameraType::Orthographic => {
            let [ew, eh] = cam.extent.unwrap();
            Projection::Orthographic {
                extent: Vec2::new(ew as f32, eh as f32),
            }
        }
    };
    let camera = Camera::look_at(
        v3(DVec3::from_array(cam.from)),
        v3(DVec3::from_array(cam.to)),
        v3(DVec3::from_array(cam.up)),
        projection,
        w,
        h,
    );

    let lights = Lights::new(b.lights, radius.max(f32::MIN_POSITIVE));
    let accel = Accel::build(b.prims, b.spheres, b.disks);
    Ok(Scene {
        camera,
        materials,
        shapes: b.shapes,
        tris: b.tris,
        normals: b.normals,
        sphere_shape: b.sphere_shape,
        disk_shape: b.disk_shape,
        accel,
        lights,
        bounds_center: center,
        bounds_radius: radius,
    })
}

fn unit(axis: usize) -> [f64; 3] {
    let mut v = [0.0; 3];
    v[axis] = 1.0;
    v
}
