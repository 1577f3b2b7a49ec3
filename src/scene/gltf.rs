//! The `gltf` shape: a .gltf or .glb file, read into world-space triangle
//! meshes, materials, textures and an optional camera.
//!
//! ```json
//! { "type": "gltf", "file": "models/duck.glb", "transform": [{"scale": 2}] }
//! ```
//!
//! - Every node of the file's scene (its default scene, else the first) is
//!   visited with its transform composed down the graph, under the shape's
//!   own `transform`. Positions are transformed in f64, normals by the
//!   inverse transpose; where the determinant is negative (a mirror) each
//!   triangle's winding is reversed so its front stays the side glTF means.
//! - Primitives may be indexed or not, in triangle, strip or fan mode
//!   (points and lines have no area and are skipped), with optional normals
//!   and texture coordinates.
//! - A metallic-roughness material becomes `principled` (base colour factor
//!   × texture, metallic, roughness, `doubleSided`); one with
//!   `KHR_materials_transmission` becomes smooth glass (`dielectric`, of
//!   `KHR_materials_ior`'s index, 1.5 by default). Emissive factor ×
//!   `KHR_materials_emissive_strength` makes the primitive an area light.
//!   `material` is the one place a glTF material becomes ours.
//! - URIs of buffers and images are either `data:` URIs or paths relative to
//!   the file, inside the asset folder (see [`super::assets`]).
//! - A file whose `extensionsRequired` names anything not in [`SUPPORTED`]
//!   is refused, naming the extension.

use super::assets::{check_relative, join_beside, percent_decode, AssetRoot};
use super::SceneError;
use crate::render::material::{Bsdf, ALPHA_MIN};
use crate::render::texture::{Filter, Texture, Wrap};
use base64::Engine;
use glam::{DMat3, DMat4, DVec3, Vec2, Vec3};

/// Extensions a file may require.
pub const SUPPORTED: &[&str] = &[
    "KHR_materials_emissive_strength",
    "KHR_materials_transmission",
    "KHR_materials_ior",
];

/// Largest file (the .gltf/.glb itself, and each buffer or image).
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// Deepest node hierarchy followed (deeper is taken as a cycle).
const MAX_DEPTH: usize = 256;

/// One primitive, placed in the world.
#[derive(Debug, Clone)]
pub struct Mesh {
    pub positions: Vec<DVec3>,
    /// Unit world-space normals, one per position.
    pub normals: Option<Vec<Vec3>>,
    /// Texture coordinates of the material's base colour texture.
    pub uvs: Option<Vec<Vec2>>,
    /// Wound so that the front is where glTF's counter-clockwise front is.
    pub triangles: Vec<[u32; 3]>,
    /// Index into [`Import::materials`].
    pub material: usize,
}

/// A glTF metallic-roughness material, as read.
#[derive(Debug, Clone, PartialEq)]
pub struct GltfMaterial {
    pub name: Option<String>,
    /// Linear RGB base colour factor, in [0, 1].
    pub base_color: [f32; 3],
    /// Index into [`Import::textures`]; it multiplies `base_color`.
    pub base_color_texture: Option<usize>,
    pub metallic: f32,
    pub roughness: f32,
    /// Emitted radiance: emissive factor × emissive strength.
    pub emission: [f32; 3],
    /// glTF's `doubleSided`: the back reflects too.
    pub double_sided: bool,
    /// `KHR_materials_transmission`'s factor (0: opaque).
    pub transmission: f32,
    /// `KHR_materials_ior` (1.5 without it).
    pub ior: f32,
}

impl Default for GltfMaterial {
    /// glTF's default material (no `material` on a primitive).
    fn default() -> Self {
        GltfMaterial {
            name: None,
            base_color: [1.0; 3],
            base_color_texture: None,
            metallic: 1.0,
            roughness: 1.0,
            emission: [0.0; 3],
            double_sided: false,
            transmission: 0.0,
            ior: 1.5,
        }
    }
}

/// Our BSDF for a glTF material: the one place the mapping is made.
/// glTF's metallic-roughness model is our `principled` material: the base
/// colour factor (the base colour texture multiplies it at each hit, see
/// [`crate::render::scene::Scene::bsdf_at`]), metallic, and α =
/// roughness² (at least [`ALPHA_MIN`]). A surface reflects on its back too
/// when it is `doubleSided`; otherwise its back is black.
///
/// Transmission makes smooth glass whatever its factor: a partly
/// transmitting (or rough) glTF glass is rendered as clear, smooth glass.
pub fn bsdf(m: &GltfMaterial) -> Bsdf {
    if m.transmission > 0.0 {
        return Bsdf::dielectric(m.ior);
    }
    Bsdf::principled(
        Vec3::from(m.base_color),
        m.metallic,
        (m.roughness * m.roughness).max(ALPHA_MIN),
        m.double_sided,
    )
}

/// A camera found in the file, in world space.
#[derive(Debug, Clone, PartialEq)]
pub struct GltfCamera {
    pub from: DVec3,
    pub to: DVec3,
    pub up: DVec3,
    pub projection: GltfProjection,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GltfProjection {
    /// Vertical field of view, degrees.
    Perspective { yfov_deg: f64 },
    /// Height of the view in world units (2 × ymag).
    Orthographic { height: f64 },
}

/// Everything a file gave.
#[derive(Debug, Clone, Default)]
pub struct Import {
    pub meshes: Vec<Mesh>,
    /// The file's materials in order, then glTF's default material.
    pub materials: Vec<GltfMaterial>,
    pub textures: Vec<Texture>,
    /// The first camera of the scene graph.
    pub camera: Option<GltfCamera>,
}

impl Import {
    pub fn triangle_count(&self) -> usize {
        self.meshes.iter().map(|m| m.triangles.len()).sum()
    }
}

/// Reads `file` (relative to `root`) under `transform`. `path` is the
/// shape's JSON pointer, for errors; at most `max_triangles` triangles are
/// read.
pub fn import(
    root: &AssetRoot,
    file: &str,
    transform: &DMat4,
    path: &str,
    max_triangles: usize,
) -> Result<Import, SceneError> {
    let file_path = format!("{path}/file");
    let bytes = root
        .read(file, MAX_FILE_BYTES)
        .map_err(|e| SceneError::invalid(&file_path, e.0))?;
    // The crate reads what it is given; a malformed file must still never
    // take the server down.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Reader {
            root,
            file,
            path: &file_path,
            max_triangles,
        }
        .read(&bytes, transform)
    }))
    .unwrap_or_else(|_| {
        Err(SceneError::invalid(
            &file_path,
            format!("{file}: the glTF file is malformed"),
        ))
    })
}

struct Reader<'a> {
    root: &'a AssetRoot,
    file: &'a str,
    path: &'a str,
    max_triangles: usize,
}

impl Reader<'_> {
    fn bad(&self, message: impl std::fmt::Display) -> SceneError {
        SceneError::invalid(self.path, format!("{}: {message}", self.file))
    }

    fn read(&self, bytes: &[u8], transform: &DMat4) -> Result<Import, SceneError> {
        let gltf = gltf::Gltf::from_slice_without_validation(bytes)
            .map_err(|e| self.bad(format!("not a glTF file: {e}")))?;
        // Before validation: a compressed mesh is not valid to a reader
        // that does not know its extension, and the clear message is that
        // the extension is not supported.
        let unsupported: Vec<&str> = gltf
            .extensions_required()
            .filter(|e| !SUPPORTED.contains(e))
            .collect();
        if let Some(first) = unsupported.first() {
            return Err(SceneError::unsupported(
                self.path,
                format!(
                    "{}: requires the glTF extension {first}{}, which is not supported (supported: {})",
                    self.file,
                    if unsupported.len() > 1 {
                        format!(" (and {})", unsupported[1..].join(", "))
                    } else {
                        String::new()
                    },
                    SUPPORTED.join(", ")
                ),
            ));
        }
        let gltf::Gltf { document, blob } = gltf;
        let document = gltf::Document::from_json(document.into_json()).map_err(|e| {
            let detail = match &e {
                gltf::Error::Validation(list) => list
                    .iter()
                    .take(3)
                    .map(|(p, err)| format!("{}: {err}", p.as_str()))
                    .collect::<Vec<_>>()
                    .join("; "),
                other => other.to_string(),
            };
            self.bad(format!("invalid glTF: {detail}"))
        })?;
        let buffers = self.buffers(&document, blob)?;
        let mut out = Import {
            materials: document
                .materials()
                .map(|m| self.material(&m))
                .chain(std::iter::once(GltfMaterial::default()))
                .collect(),
            ..Import::default()
        };
        let mut texture_of = std::collections::HashMap::new();
        for (i, m) in document.materials().enumerate() {
            if let Some(info) = m.pbr_metallic_roughness().base_color_texture() {
                let t = info.texture();
                let ix = match texture_of.get(&t.index()) {
                    Some(&ix) => ix,
                    None => {
                        let tex = self.texture(&t, &buffers)?;
                        out.textures.push(tex);
                        texture_of.insert(t.index(), out.textures.len() - 1);
                        out.textures.len() - 1
                    }
                };
                out.materials[i].base_color_texture = Some(ix);
            }
        }
        let Some(scene) = document
            .default_scene()
            .or_else(|| document.scenes().next())
        else {
            return Err(self.bad("the file has no scene"));
        };
        let mut stack: Vec<(gltf::Node, DMat4, usize)> =
            scene.nodes().map(|n| (n, *transform, 0)).collect();
        stack.reverse();
        while let Some((node, parent, depth)) = stack.pop() {
            if depth > MAX_DEPTH {
                return Err(self.bad(format!(
                    "the node hierarchy is deeper than {MAX_DEPTH} (a cycle?)"
                )));
            }
            let local =
                DMat4::from_cols_array_2d(&node.transform().matrix().map(|c| c.map(f64::from)));
            let world = parent * local;
            if !world.is_finite() {
                return Err(self.bad(format!("node {} has a non-finite transform", node.index())));
            }
            if let Some(mesh) = node.mesh() {
                for prim in mesh.primitives() {
                    self.primitive(&prim, mesh.index(), &world, &buffers, &document, &mut out)?;
                }
            }
            if let (Some(cam), None) = (node.camera(), &out.camera) {
                out.camera = Some(camera(&cam, &world));
            }
            let children: Vec<_> = node.children().collect();
            for c in children.into_iter().rev() {
                stack.push((c, world, depth + 1));
            }
        }
        Ok(out)
    }

    /// The data of every buffer: the GLB's binary chunk, a data: URI, or a
    /// file beside this one.
    fn buffers(
        &self,
        document: &gltf::Document,
        mut blob: Option<Vec<u8>>,
    ) -> Result<Vec<Vec<u8>>, SceneError> {
        let mut out = Vec::new();
        for b in document.buffers() {
            let data = match b.source() {
                gltf::buffer::Source::Bin => blob.take().ok_or_else(|| {
                    self.bad("buffer 0 refers to a GLB binary chunk that is not there")
                })?,
                gltf::buffer::Source::Uri(uri) => {
                    self.uri(uri, &format!("buffer {}", b.index()))?
                }
            };
            if data.len() < b.length() {
                return Err(self.bad(format!(
                    "buffer {} holds {} bytes, fewer than its byteLength {}",
                    b.index(),
                    data.len(),
                    b.length()
                )));
            }
            out.push(data);
        }
        Ok(out)
    }

    /// The bytes a URI inside the file names.
    fn uri(&self, uri: &str, what: &str) -> Result<Vec<u8>, SceneError> {
        if let Some(rest) = uri.strip_prefix("data:") {
            let Some((meta, payload)) = rest.split_once(',') else {
                return Err(self.bad(format!("{what}: a data: URI without ','")));
            };
            if !meta.ends_with(";base64") {
                return Err(self.bad(format!("{what}: only base64 data: URIs are supported")));
            }
            return base64::engine::general_purpose::STANDARD
                .decode(payload)
                .map_err(|e| self.bad(format!("{what}: bad base64 in its data: URI: {e}")));
        }
        let refused = |e: super::assets::AssetError| {
            if e.0.starts_with(&format!("{uri:?}")) {
                self.bad(format!("{what} uri {}", e.0))
            } else {
                self.bad(format!("{what} uri {uri:?}: {}", e.0))
            }
        };
        let decoded = percent_decode(uri).map_err(refused)?;
        check_relative(&decoded).map_err(refused)?;
        self.root
            .read(&join_beside(self.file, &decoded), MAX_FILE_BYTES)
            .map_err(refused)
    }

    fn material(&self, m: &gltf::Material) -> GltfMaterial {
        let pbr = m.pbr_metallic_roughness();
        let [r, g, b, _a] = pbr.base_color_factor();
        let strength = m.emissive_strength().unwrap_or(1.0);
        let unit = |x: f32| {
            if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                0.0
            }
        };
        let nonneg = |x: f32| if x.is_finite() { x.max(0.0) } else { 0.0 };
        GltfMaterial {
            name: m.name().map(str::to_string),
            base_color: [unit(r), unit(g), unit(b)],
            base_color_texture: None,
            metallic: unit(pbr.metallic_factor()),
            roughness: unit(pbr.roughness_factor()),
            emission: m.emissive_factor().map(|e| nonneg(e) * nonneg(strength)),
            double_sided: m.double_sided(),
            transmission: m
                .transmission()
                .map_or(0.0, |t| unit(t.transmission_factor())),
            ior: m
                .ior()
                .filter(|i| i.is_finite() && *i >= 1.0)
                .unwrap_or(1.5),
        }
    }

    fn texture(&self, t: &gltf::Texture, buffers: &[Vec<u8>]) -> Result<Texture, SceneError> {
        let img = t.source();
        let what = format!("image {}", img.index());
        let bytes = match img.source() {
            gltf::image::Source::View { view, .. } => {
                let data = &buffers[view.buffer().index()];
                let (start, len) = (view.offset(), view.length());
                data.get(start..start.saturating_add(len))
                    .ok_or_else(|| self.bad(format!("{what}: its buffer view is out of range")))?
                    .to_vec()
            }
            gltf::image::Source::Uri { uri, .. } => self.uri(uri, &what)?,
        };
        let decoded = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| self.bad(format!("{what}: {e}")))?
            .decode()
            .map_err(|e| self.bad(format!("{what} cannot be decoded: {e}")))?
            .into_rgb8();
        let (w, h) = decoded.dimensions();
        let texels = decoded.pixels().map(|p| p.0).collect();
        let s = t.sampler();
        let wrap = |m: gltf::texture::WrappingMode| match m {
            gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
            gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
            gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
        };
        let filter = match s.mag_filter() {
            Some(gltf::texture::MagFilter::Nearest) => Filter::Nearest,
            _ => Filter::Bilinear,
        };
        Texture::new(w, h, texels, [wrap(s.wrap_s()), wrap(s.wrap_t())], filter)
            .ok_or_else(|| self.bad(format!("{what} is empty")))
    }

    fn primitive(
        &self,
        prim: &gltf::Primitive,
        mesh: usize,
        world: &DMat4,
        buffers: &[Vec<u8>],
        document: &gltf::Document,
        out: &mut Import,
    ) -> Result<(), SceneError> {
        use gltf::mesh::Mode;
        let mode = prim.mode();
        if !matches!(
            mode,
            Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
        ) {
            return Ok(()); // points and lines have no area
        }
        let material = prim
            .material()
            .index()
            .unwrap_or(document.materials().len());
        let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
        let what = format!("mesh {mesh} primitive {}", prim.index());
        let Some(pos_acc) = prim.get(&gltf::Semantic::Positions) else {
            return Err(self.bad(format!("{what} has no POSITION")));
        };
        let n = pos_acc.count();
        let index_count = prim.indices().map_or(n, |a| a.count());
        let tri_count = match mode {
            Mode::Triangles => index_count / 3,
            _ => index_count.saturating_sub(2),
        };
        if out.triangle_count() + tri_count > self.max_triangles {
            return Err(SceneError::too_large(
                self.path,
                format!(
                    "{}: more than {} triangles (the scene's limit)",
                    self.file, self.max_triangles
                ),
            ));
        }
        let positions: Vec<DVec3> = reader
            .read_positions()
            .ok_or_else(|| self.bad(format!("{what}: POSITION cannot be read")))?
            .map(|p| world.transform_point3(DVec3::from_array(p.map(f64::from))))
            .collect();
        if positions.iter().any(|p| !p.is_finite()) {
            return Err(self.bad(format!("{what}: a position is not finite")));
        }
        let nm: DMat3 = DMat3::from_mat4(*world).inverse().transpose();
        let normals = match reader.read_normals() {
            Some(it) => {
                let v: Vec<Vec3> = it
                    .map(|nv| {
                        (nm * DVec3::from_array(nv.map(f64::from)))
                            .normalize_or_zero()
                            .as_vec3()
                    })
                    .collect();
                (v.len() == n).then_some(v)
            }
            None => None,
        };
        let uv_set = document
            .materials()
            .nth(material)
            .and_then(|m| m.pbr_metallic_roughness().base_color_texture())
            .map(|i| i.tex_coord());
        let uvs = match uv_set.and_then(|set| reader.read_tex_coords(set)) {
            Some(it) => {
                let v: Vec<Vec2> = it.into_f32().map(Vec2::from_array).collect();
                (v.len() == n).then_some(v)
            }
            None => None,
        };
        let indices: Vec<u32> = match reader.read_indices() {
            Some(it) => it.into_u32().collect(),
            None if prim.indices().is_some() => {
                return Err(self.bad(format!("{what}: its indices cannot be read")));
            }
            None => (0..n as u32).collect(),
        };
        if let Some(bad) = indices.iter().find(|&&i| i as usize >= n) {
            return Err(self.bad(format!(
                "{what}: index {bad} is out of range ({n} positions)"
            )));
        }
        let mut triangles: Vec<[u32; 3]> = match mode {
            Mode::Triangles => indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect(),
            Mode::TriangleStrip => (0..indices.len().saturating_sub(2))
                .map(|i| {
                    // Every other triangle of a strip is wound the other way.
                    if i % 2 == 0 {
                        [indices[i], indices[i + 1], indices[i + 2]]
                    } else {
                        [indices[i + 1], indices[i], indices[i + 2]]
                    }
                })
                .collect(),
            _ => (1..indices.len().saturating_sub(1))
                .map(|i| [indices[0], indices[i], indices[i + 1]])
                .collect(),
        };
        if DMat3::from_mat4(*world).determinant() < 0.0 {
            for t in &mut triangles {
                t.swap(1, 2);
            }
        }
        out.meshes.push(Mesh {
            positions,
            normals,
            uvs,
            triangles,
            material,
        });
        Ok(())
    }
}

fn camera(cam: &gltf::Camera, world: &DMat4) -> GltfCamera {
    let from = world.transform_point3(DVec3::ZERO);
    let forward = world.transform_vector3(-DVec3::Z).normalize_or(-DVec3::Z);
    let up = world.transform_vector3(DVec3::Y).normalize_or(DVec3::Y);
    let projection = match cam.projection() {
        gltf::camera::Projection::Perspective(p) => GltfProjection::Perspective {
            yfov_deg: (p.yfov() as f64).to_degrees(),
        },
        gltf::camera::Projection::Orthographic(o) => GltfProjection::Orthographic {
            height: 2.0 * o.ymag().abs() as f64 * world.transform_vector3(DVec3::Y).length(),
        },
    };
    GltfCamera {
        from,
        to: from + forward,
        up,
        projection,
    }
}
