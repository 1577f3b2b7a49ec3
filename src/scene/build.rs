//! From a validated [`SceneDesc`] to a [`render::Scene`]: transforms applied
//! in f64, quads and cubes turned into triangles wound so that their
//! geometric normal is the transformed (inverse-transpose) normal, emitters
//! turned into lights, and the BVH built.

use super::assets::AssetRoot;
use super::desc::*;
use super::SceneError;
use crate::render::accel::{Accel, BoxPrims, Prim};
use crate::render::camera::{Camera, Projection};
use crate::render::envmap::{EnvMap, MapLight};
use crate::render::light::{Emitter, Light, Lights};
use crate::render::material::{AlphaMode, Bsdf, Fresnel, Material, TexRef, ALPHA_MIN};
use crate::render::scene::{Scene, Shape, TriInfo};
use crate::render::shape::{Disk, Sphere};
use crate::render::texture::Texture;
use glam::{Affine3A, DMat3, DMat4, DVec3, Vec2, Vec3, Vec4};
use std::ops::Range;
use std::sync::Arc;

/// Limits on what a scene may ask for, and where its files may be.
#[derive(Clone, Debug)]
pub struct BuildLimits {
    pub max_triangles: usize,
    /// The folder `gltf` shapes are read from (the scene file's folder, or
    /// the server's asset folder); without one, a `gltf` shape is refused.
    pub asset_root: Option<AssetRoot>,
}

impl Default for BuildLimits {
    fn default() -> Self {
        BuildLimits {
            max_triangles: 20_000_000,
            asset_root: None,
        }
    }
}

impl BuildLimits {
    /// The default limits, with files read from `root`.
    pub fn with_assets(root: impl Into<std::path::PathBuf>) -> Self {
        BuildLimits {
            asset_root: Some(AssetRoot::new(root)),
            ..BuildLimits::default()
        }
    }

    /// The default limits, with files read from the bundled ones.
    pub fn bundled() -> Self {
        BuildLimits {
            asset_root: Some(AssetRoot::bundled()),
            ..BuildLimits::default()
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
    uvs: Vec<Vec2>,
    materials: Vec<Material>,
    textures: Vec<Texture>,
    spheres: Vec<Sphere>,
    sphere_shape: Vec<u32>,
    disks: Vec<Disk>,
    disk_shape: Vec<u32>,
    /// The cubes among the triangles (tested as boxes where they can be).
    cubes: Vec<BoxPrims>,
    shapes: Vec<Shape>,
    lights: Vec<Light>,
    warnings: Vec<String>,
    lo: DVec3,
    hi: DVec3,
}

impl Builder {
    fn extend_bounds(&mut self, p: DVec3) {
        self.lo = self.lo.min(p);
        self.hi = self.hi.max(p);
    }

    /// Adds triangles (world space, f64) of shape `shape` as primitives,
    /// after the last, dropping degenerate ones (see [`Builder::emitter`]
    /// for a shape's light): the `n` triangles `tri(0..n)`. `facing`, when
    /// given, is the normal each triangle's winding must agree with; the
    /// index triples point into `normals` and `uvs`.
    fn add_triangles(
        &mut self,
        shape: u32,
        n: usize,
        tri: impl Fn(usize) -> ([DVec3; 3], Option<DVec3>, Option<[u32; 3]>) + Sync,
    ) -> Range<usize> {
        self.add_triangles_uv(shape, n, |i| {
            let (p, f, normals) = tri(i);
            (p, f, normals, None)
        })
    }

    /// Adds the triangles `tri(0..n)` of shape `shape` (those with area in
    /// f32); returns the range of primitives they took.
    ///
    /// A million-triangle mesh is converted on every thread, in chunks, in
    /// two passes: one counts each chunk's triangles with area and bounds
    /// its vertices, the other writes each chunk's primitives straight into
    /// its own share of the lists (where the counts put it). So the result
    /// is the serial loop's, and each list is written once.
    fn add_triangles_uv(
        &mut self,
        shape: u32,
        n: usize,
        tri: impl Fn(usize) -> Tri + Sync,
    ) -> Range<usize> {
        use rayon::prelude::*;
        const CHUNK: usize = 1 << 14;
        let chunk = |c: usize| c * CHUNK..((c + 1) * CHUNK).min(n);
        // f32 vertices, or None for a triangle without area in f32 (zero
        // area, repeated vertices): it can never be hit and takes no part
        // in light sampling.
        let with_area = |p: [DVec3; 3]| {
            let pf = p.map(v3);
            ((pf[1] - pf[0]).cross(pf[2] - pf[0]).length_squared() != 0.0).then_some(pf)
        };
        let counted: Vec<(usize, DVec3, DVec3)> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let (mut kept, mut lo, mut hi) = (0, DVec3::INFINITY, DVec3::NEG_INFINITY);
                for i in chunk(c) {
                    let p = tri(i).0;
                    for q in p {
                        (lo, hi) = (lo.min(q), hi.max(q));
                    }
                    kept += with_area(p).is_some() as usize;
                }
                (kept, lo, hi)
            })
            .collect();
        let kept: usize = counted.iter().map(|c| c.0).sum();
        let (first, first_tri) = (self.prims.len(), self.tris.len());
        // Grown once for a whole mesh: a million triangles grown by doubling
        // would be copied about twice over and touch twice the pages.
        self.prims.reserve(kept);
        self.tris.reserve(kept);
        let mut shares = Vec::with_capacity(counted.len());
        let mut prims = &mut self.prims.spare_capacity_mut()[..kept];
        let mut infos = &mut self.tris.spare_capacity_mut()[..kept];
        let mut id = first_tri as u32;
        for (c, &(count, lo, hi)) in counted.iter().enumerate() {
            (self.lo, self.hi) = (self.lo.min(lo), self.hi.max(hi));
            let (p, rest) = std::mem::take(&mut prims).split_at_mut(count);
            prims = rest;
            let (t, rest) = std::mem::take(&mut infos).split_at_mut(count);
            infos = rest;
            shares.push((c, id, p, t));
            id += count as u32;
        }
        shares.into_par_iter().for_each(|(c, id, prims, infos)| {
            let mut k = 0;
            for i in chunk(c) {
                let (mut p, facing, mut normals, mut uvs) = tri(i);
                let Some(mut pf) = with_area(p) else {
                    continue;
                };
                if let Some(f) = facing {
                    if (p[1] - p[0]).cross(p[2] - p[0]).dot(f) < 0.0 {
                        p.swap(1, 2);
                        pf.swap(1, 2);
                        if let Some(ix) = normals.as_mut() {
                            ix.swap(1, 2);
                        }
                        if let Some(ix) = uvs.as_mut() {
                            ix.swap(1, 2);
                        }
                    }
                }
                prims[k].write(Prim::Tri {
                    p: pf,
                    tri: id + k as u32,
                });
                infos[k].write(TriInfo {
                    shape,
                    normals,
                    uvs,
                });
                k += 1;
            }
            assert_eq!(k, prims.len(), "a chunk's count and its triangles disagree");
        });
        // SAFETY: every share was written whole (the assertion above), and
        // the shares tile the first `kept` items of the spare capacity.
        unsafe {
            self.prims.set_len(first + kept);
            self.tris.set_len(first_tri + kept);
        }
        first..self.prims.len()
    }

    /// The emitter of the triangles among primitives `prims` (a shape's),
    /// or None when the shape does not emit or they have no area. Nothing
    /// is computed for a shape that does not emit: most of a large scene's
    /// triangles.
    fn emitter(&self, prims: Range<usize>, emission: Vec3) -> Option<Emitter> {
        if emission == Vec3::ZERO {
            return None;
        }
        let (tris, prims): (Vec<[Vec3; 3]>, Vec<u32>) = prims
            .filter_map(|i| match self.prims[i] {
                Prim::Tri { p, .. } => Some((p, i as u32)),
                _ => None,
            })
            .unzip();
        let area: f64 = tris
            .iter()
            .map(|t| 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length() as f64)
            .sum();
        let normals = tris
            .iter()
            .map(|t| (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero())
            .collect();
        (area > 0.0).then_some(Emitter::Triangles {
            tris,
            normals,
            area: area as f32,
            prims,
        })
    }

    /// Adds a shape, an area light when it emits and has area.
    fn push_shape(&mut self, material: Option<u32>, emission: Vec3, emitter: Option<Emitter>) {
        self.push_shape_varying(Shape::new(material, None, emission), Vec3::ONE, emitter)
    }

    /// Adds `shape` (its `light` filled here), an area light when it emits
    /// and has area. `mean` is the mean its emissive texture and coverage
    /// multiply its emission by: what weighs the light's choice.
    fn push_shape_varying(&mut self, mut shape: Shape, mean: Vec3, emitter: Option<Emitter>) {
        let varying = shape.emission_texture.is_some()
            || shape
                .material
                .is_some_and(|m| self.materials[m as usize].alpha_mode != AlphaMode::Opaque);
        let index = self.shapes.len() as u32;
        shape.light = match emitter {
            Some(emitter) if shape.emission != Vec3::ZERO => {
                self.lights.push(Light::Area {
                    emitter,
                    le: shape.emission * mean,
                    varying: varying.then_some(index),
                });
                Some(self.lights.len() as u32 - 1)
            }
            _ => None,
        };
        if shape.light.is_none() {
            shape.emission = Vec3::ZERO;
            shape.emission_texture = None;
        }
        self.shapes.push(shape);
    }

    /// Adds the meshes of a glTF file as shapes: one per material, so each
    /// emissive material is one light. `material`/`emission` given on the
    /// shape replace the file's (and with them its textures).
    fn add_gltf(
        &mut self,
        imp: super::gltf::Import,
        material: Option<u32>,
        emission: Option<Vec3>,
    ) {
        use crate::render::texture::Encoding;
        let tex_base = self.textures.len() as u32;
        self.textures.extend(imp.textures);
        self.warnings.extend(imp.warnings);
        let mut by_material: Vec<Vec<super::gltf::Mesh>> = vec![Vec::new(); imp.materials.len()];
        for m in imp.meshes {
            let k = m.material;
            by_material[k].push(m);
        }
        for (gm, meshes) in imp.materials.iter().zip(by_material) {
            if meshes.is_empty() {
                continue;
            }
            let own = material.is_none();
            let mat = material.unwrap_or_else(|| {
                self.materials.push(super::gltf::material(gm, tex_base));
                self.materials.len() as u32 - 1
            });
            let emission_texture =
                gm.emissive_texture
                    .filter(|_| emission.is_none())
                    .map(|t| TexRef {
                        texture: tex_base + t.texture as u32,
                        set: t.set,
                        transform: t.transform,
                    });
            // The texture data its vertices keep: the sets its own textures
            // use, and tangents for a normal map.
            let sets: u8 = if own || emission_texture.is_some() {
                gm.uv_sets().max().map_or(0, |m| m + 1)
            } else {
                0
            };
            let want_tangents = own && gm.normal_texture.is_some() && sets > 0;
            let shape = self.shapes.len() as u32;
            let first = self.prims.len();
            for mesh in meshes {
                let nbase = self.normals.len() as u32;
                if let Some(n) = &mesh.normals {
                    self.normals.extend_from_slice(n);
                }
                let ubase = self.uvs.len() as u32;
                let stride = sets as u32 + 2 * want_tangents as u32;
                let has_uv = sets > 0 && mesh.uvs.iter().any(Option::is_some);
                if has_uv {
                    for i in 0..mesh.positions.len() {
                        for s in 0..sets as usize {
                            self.uvs
                                .push(mesh.uvs[s].as_ref().map_or(Vec2::ZERO, |u| u[i]));
                        }
                        if want_tangents {
                            let t = mesh.tangents.as_ref().map_or(Vec4::ZERO, |t| t[i]);
                            self.uvs.push(Vec2::new(t.x, t.y));
                            self.uvs.push(Vec2::new(t.z, t.w));
                        }
                    }
                }
                let has_n = mesh.normals.is_some();
                let pos = &mesh.positions;
                let tris = &mesh.triangles;
                self.add_triangles_uv(shape, tris.len(), |k| {
                    let t = tris[k];
                    (
                        t.map(|i| pos[i as usize]),
                        None,
                        has_n.then(|| t.map(|i| nbase + i)),
                        has_uv.then(|| t.map(|i| ubase + i * stride)),
                    )
                });
            }
            let le = emission.unwrap_or(Vec3::from(gm.emission));
            // The mean the texture and the coverage multiply the emission
            // by, over the texture's texels: only the light's choice
            // depends on it.
            let mut mean = emission_texture.map_or(Vec3::ONE, |t| {
                self.textures[t.texture as usize]
                    .image
                    .mean(Encoding::Srgb)
                    .truncate()
            });
            if own && gm.alpha_mode != AlphaMode::Opaque {
                mean *= gm.alpha;
            }
            let mut sh = Shape::new(Some(mat), None, le);
            sh.emission_texture = emission_texture;
            sh.uv_sets = sets;
            sh.tangents = want_tangents;
            let emitter = self.emitter(first..self.prims.len(), le);
            self.push_shape_varying(sh, mean, emitter);
        }
    }
}

/// A triangle to add: vertices, the normal to face, and indices of its
/// vertex normals and texture coordinates.
type Tri = (
    [DVec3; 3],
    Option<DVec3>,
    Option<[u32; 3]>,
    Option<[u32; 3]>,
);

/// Normal matrix: the inverse transpose of the linear part.
fn normal_matrix(m: &DMat4) -> DMat3 {
    DMat3::from_mat4(*m).inverse().transpose()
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

/// The BSDF of a validated material description.
fn bsdf(m: &MaterialDesc) -> Bsdf {
    // α = roughness², kept at least ALPHA_MIN where the lobe is rough.
    let alpha = |r: f64| ((r * r) as f32).max(ALPHA_MIN);
    match m {
        MaterialDesc::Diffuse(DiffuseDesc { albedo }) => Bsdf::lambert(rgb(Some(*albedo))),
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
            // Roughness 0 is the perfect mirror.
            let a = if c.roughness == 0.0 {
                0.0
            } else {
                alpha(c.roughness)
            };
            Bsdf::conductor(fresnel, a, c.two_sided)
        }
        MaterialDesc::Dielectric(d) => Bsdf::dielectric(d.ior as f32),
        MaterialDesc::Principled(p) => Bsdf::principled(
            rgb(Some(p.base_color)),
            p.metallic as f32,
            alpha(p.roughness),
            p.two_sided,
        ),
    }
}

/// The files of a scene, imported once: what [`import_files`] read for
/// each shape (glTF files; None for shapes that name no file) and for each
/// light (environment maps, shared by `Arc`), which [`build_imported`] then
/// builds from without reading them again.
#[derive(Clone, Debug, Default)]
pub struct Imports {
    shapes: Vec<Option<super::gltf::Import>>,
    maps: Vec<Option<Arc<EnvMap>>>,
}

/// Reads every file the scene names, as the build needs them: a missing or
/// refused file, an unsupported extension, too many triangles or a missing
/// camera are found here, before any building.
pub fn import_files(desc: &SceneDesc, limits: &BuildLimits) -> Result<Imports, SceneError> {
    let mut triangles = triangle_count(desc);
    if triangles > limits.max_triangles {
        return Err(SceneError::too_large(
            "/shapes",
            format!(
                "the scene has {triangles} triangles, more than the limit of {}",
                limits.max_triangles
            ),
        ));
    }
    let mut camera = None;
    let mut imports = Vec::with_capacity(desc.shapes.len());
    for (i, sd) in desc.shapes.iter().enumerate() {
        let ShapeDesc::Gltf(g) = sd else {
            imports.push(None);
            continue;
        };
        let path = format!("/shapes/{i}");
        let Some(root) = &limits.asset_root else {
            return Err(SceneError::unsupported(
                format!("{path}/file"),
                "gltf shapes need a folder to read files from (a scene file's folder, or the server's asset folder); this scene was given none",
            ));
        };
        let m = sd.transform(&path)?;
        let budget = limits.max_triangles.saturating_sub(triangles);
        let imp = super::gltf::import(root, &g.file, &m, &path, budget)?;
        triangles += imp.triangle_count();
        if camera.is_none() {
            camera = imp.camera.clone();
        }
        imports.push(Some(imp));
    }
    if desc.camera.is_none() {
        gltf_camera_of(camera, desc.resolution())?;
    }
    let maps = import_maps(desc, limits)?;
    Ok(Imports {
        shapes: imports,
        maps,
    })
}

/// Reads the environment maps the scene names, one per light (None for
/// lights that name no file): a missing, refused, unreadable or oversized
/// map is found here. Scenes that name the same file share one decoded
/// map ([`super::assets::environment_map`]).
fn import_maps(
    desc: &SceneDesc,
    limits: &BuildLimits,
) -> Result<Vec<Option<Arc<EnvMap>>>, SceneError> {
    let mut maps = Vec::with_capacity(desc.lights.len());
    for (i, l) in desc.lights.iter().enumerate() {
        let LightDesc::Environment(EnvironmentDesc {
            file: Some(file), ..
        }) = l
        else {
            maps.push(None);
            continue;
        };
        let fp = format!("/lights/{i}/file");
        let Some(root) = &limits.asset_root else {
            return Err(SceneError::unsupported(
                fp,
                "environment maps need a folder to read files from (a scene file's folder, or the server's asset folder); this scene was given none",
            ));
        };
        let map = super::assets::environment_map(root, file).map_err(|e| {
            if e.too_large {
                SceneError::too_large(&fp, e.message)
            } else {
                SceneError::invalid(&fp, e.message)
            }
        })?;
        maps.push(Some(map));
    }
    Ok(maps)
}

/// The light of an `environment`: constant, or the map [`import_maps`]
/// read for it, scaled and turned.
fn environment_light(
    env: &EnvironmentDesc,
    path: &str,
    map: Option<Arc<EnvMap>>,
) -> Result<Light, SceneError> {
    if env.file.is_none() {
        return Ok(Light::Environment {
            radiance: rgb(env.radiance),
        });
    }
    let map = map
        .ok_or_else(|| SceneError::invalid(format!("{path}/file"), "the file was not imported"))?;
    let r = env.rotation(path)?;
    Ok(Light::EnvironmentMap(MapLight::new(
        map,
        env.scale.unwrap_or(1.0) as f32,
        r.as_mat3(),
    )))
}

/// Validates, imports the scene's files and builds: for a description made
/// in code. A parsed scene ([`super::SceneSource::load`]) is already
/// validated and imported and goes to [`build_imported`].
pub fn build(desc: &SceneDesc, limits: &BuildLimits) -> Result<Scene, SceneError> {
    desc.validate()?;
    let imports = import_files(desc, limits)?;
    build_imported(desc, imports)
}

/// Builds the render scene of a validated description from its imported
/// files (which [`import_files`] checked against the limits).
pub fn build_imported(desc: &SceneDesc, mut imports: Imports) -> Result<Scene, SceneError> {
    let names: Vec<&String> = desc.materials.keys().collect();
    let materials: Vec<Material> = desc
        .materials
        .values()
        .map(|m| Material::new(bsdf(m)))
        .collect();
    let mut b = Builder {
        prims: Vec::new(),
        tris: Vec::new(),
        normals: Vec::new(),
        uvs: Vec::new(),
        materials,
        textures: Vec::new(),
        spheres: Vec::new(),
        sphere_shape: Vec::new(),
        disks: Vec::new(),
        disk_shape: Vec::new(),
        cubes: Vec::new(),
        shapes: Vec::new(),
        lights: Vec::new(),
        warnings: Vec::new(),
        lo: DVec3::splat(f64::INFINITY),
        hi: DVec3::splat(f64::NEG_INFINITY),
    };

    let mut gltf_camera = None;
    for (i, sd) in desc.shapes.iter().enumerate() {
        let path = format!("/shapes/{i}");
        let surface = sd.surface();
        let material = surface
            .material
            .as_ref()
            .map(|n| names.iter().position(|m| *m == n).unwrap() as u32);
        let emission = rgb(surface.emission);
        let shape = b.shapes.len() as u32;
        let m = sd.transform(&path)?;
        let nm = normal_matrix(&m);
        let emitter = match sd {
            ShapeDesc::Quad(_) => {
                let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .map(|(x, y)| m.transform_point3(DVec3::new(x, y, 0.0)));
                let f = nm * DVec3::Z;
                let tris = [[c[0], c[1], c[2]], [c[0], c[2], c[3]]];
                let added = b.add_triangles(shape, 2, |k| (tris[k], Some(f), None));
                b.emitter(added, emission)
            }
            ShapeDesc::Cube(_) => {
                let mut tris = Vec::with_capacity(12);
                let mut swapped = [false; 6];
                for axis in 0..3 {
                    for (side, sign) in [-1.0f64, 1.0].into_iter().enumerate() {
                        let mut n = DVec3::ZERO;
                        n[axis] = sign;
                        let (u, v) = (
                            DVec3::from_array(unit((axis + 1) % 3)),
                            DVec3::from_array(unit((axis + 2) % 3)),
                        );
                        let c = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                            .map(|(x, y)| m.transform_point3(n + u * x + v * y));
                        let f = nm * n;
                        // As `add_triangles` winds them (both alike).
                        swapped[axis * 2 + side] = (c[1] - c[0]).cross(c[2] - c[0]).dot(f) < 0.0;
                        tris.push(([c[0], c[1], c[2]], Some(f), None));
                        tris.push(([c[0], c[2], c[3]], Some(f), None));
                    }
                }
                let added = b.add_triangles(shape, tris.len(), |k| tris[k]);
                if added.len() == 12 {
                    b.cubes.push(BoxPrims {
                        to_world: m,
                        first: added.start as u32,
                        swapped,
                    });
                }
                b.emitter(added, emission)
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
                let pos: Vec<DVec3> = {
                    use rayon::prelude::*;
                    mesh.positions
                        .par_iter()
                        .map(|p| m.transform_point3(DVec3::from_array(*p)))
                        .collect()
                };
                let has_normals = mesh.normals.is_some();
                let indices = &mesh.indices;
                let added = b.add_triangles(shape, indices.len(), |k| {
                    let t = indices[k];
                    let ix = has_normals.then(|| [base + t[0], base + t[1], base + t[2]]);
                    (
                        [pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]],
                        None,
                        ix,
                    )
                });
                b.emitter(added, emission)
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
                let prim = b.prims.len() as u32;
                b.prims.push(Prim::Sphere(b.spheres.len() as u32));
                b.spheres.push(sphere);
                b.sphere_shape.push(shape);
                Some(Emitter::Sphere { sphere, prim })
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
                let prim = b.prims.len() as u32;
                b.prims.push(Prim::Disk(b.disks.len() as u32));
                b.disks.push(disk);
                b.disk_shape.push(shape);
                Some(Emitter::Disk { disk, prim })
            }
            ShapeDesc::Gltf(_) => {
                let imp = imports
                    .shapes
                    .get_mut(i)
                    .and_then(Option::take)
                    .ok_or_else(|| {
                        SceneError::invalid(format!("{path}/file"), "the file was not imported")
                    })?;
                if gltf_camera.is_none() {
                    gltf_camera = imp.camera.clone();
                }
                b.add_gltf(imp, material, surface.emission.map(|e| rgb(Some(e))));
                continue;
            }
        };
        b.push_shape(material, emission, emitter);
    }

    for (i, l) in desc.lights.iter().enumerate() {
        b.lights.push(match l {
            LightDesc::Point(PointLightDesc {
                position,
                intensity,
            }) => Light::Point {
                p: v3(DVec3::from_array(*position)),
                intensity: rgb(Some(*intensity)),
            },
            LightDesc::Environment(env) => environment_light(
                env,
                &format!("/lights/{i}"),
                imports.maps.get_mut(i).and_then(Option::take),
            )?,
        });
    }

    let (center, radius) = if b.lo.x <= b.hi.x {
        let c = 0.5 * (b.lo + b.hi);
        (v3(c), (0.5 * (b.hi - b.lo).length()) as f32)
    } else {
        (Vec3::ZERO, 1.0)
    };

    let camera = match &desc.camera {
        Some(cam) => {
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
            Camera::look_at(
                v3(DVec3::from_array(cam.from)),
                v3(DVec3::from_array(cam.to)),
                v3(DVec3::from_array(cam.up)),
                projection,
                w,
                h,
            )
        }
        None => gltf_camera_of(gltf_camera, desc.resolution())?,
    };

    let lights = Lights::new(b.lights, radius.max(f32::MIN_POSITIVE));
    let accel = Accel::build_with_boxes(b.prims, b.spheres, b.disks, &b.cubes);
    let cutouts = b
        .shapes
        .iter()
        .filter_map(|s| s.material)
        .any(|m| b.materials[m as usize].alpha_mode != AlphaMode::Opaque);
    Ok(Scene {
        cutouts,
        warnings: b.warnings,
        camera,
        materials: b.materials,
        textures: b.textures,
        shapes: b.shapes,
        tris: b.tris,
        normals: b.normals,
        uvs: b.uvs,
        sphere_shape: b.sphere_shape,
        disk_shape: b.disk_shape,
        accel,
        lights,
        bounds_center: center,
        bounds_radius: radius,
    })
}

/// The camera of a scene that names none: the glTF file's, at the scene's
/// resolution (its aspect ratio wins over the file's).
fn gltf_camera_of(
    cam: Option<super::gltf::GltfCamera>,
    [w, h]: [u32; 2],
) -> Result<Camera, SceneError> {
    use super::gltf::GltfProjection;
    let Some(cam) = cam else {
        return Err(SceneError::invalid(
            "/camera",
            "the scene has no camera and none of its glTF files has one: add a camera",
        ));
    };
    let bad = |what: &str| {
        SceneError::invalid(
            "/camera",
            format!("the scene has no camera, and the glTF file's camera {what}"),
        )
    };
    let forward = cam.to - cam.from;
    if !(cam.from.is_finite() && forward.is_finite() && cam.up.is_finite())
        || forward.length() == 0.0
        || forward.normalize().cross(cam.up.normalize()).length() < 1e-6
    {
        return Err(bad(
            "is degenerate (its transform flattens or loses the view direction)",
        ));
    }
    let projection = match cam.projection {
        GltfProjection::Perspective { yfov_deg } => {
            if !(yfov_deg > 0.0 && yfov_deg < 180.0) {
                return Err(bad(&format!("has yfov {yfov_deg}°, not between 0 and 180")));
            }
            Projection::Perspective {
                tan_half: (yfov_deg.to_radians() * 0.5).tan() as f32,
            }
        }
        GltfProjection::Orthographic { height } => {
            if !(height.is_finite() && height > 0.0) {
                return Err(bad("has no height (ymag)"));
            }
            Projection::Orthographic {
                extent: Vec2::new((height * w as f64 / h as f64) as f32, height as f32),
            }
        }
    };
    Ok(Camera::look_at(
        v3(cam.from),
        v3(cam.to),
        v3(cam.up),
        projection,
        w,
        h,
    ))
}

fn unit(axis: usize) -> [f64; 3] {
    let mut v = [0.0; 3];
    v[axis] = 1.0;
    v
}
