//! The scene format (JSON, version 1): serde types, validation that names
//! the JSON pointer of every bad value, and the build of a [`render::Scene`].
//!
//! ```json
//! {
//!   "camera": {"type": "perspective", "from": [0, 0, 3.9], "to": [0, 0, 0],
//!              "up": [0, 1, 0], "fov": 39.3077, "resolution": [256, 256]},
//!   "materials": {"white": {"type": "diffuse", "albedo": [0.8, 0.8, 0.8]}},
//!   "shapes": [
//!     {"type": "quad", "material": "white", "transform": [{"scale": 2}]},
//!     {"type": "sphere", "center": [0, 1, 0], "radius": 0.2, "emission": 10}
//!   ],
//!   "lights": [{"type": "point", "position": [0, 0, 0], "intensity": 3.14}]
//! }
//! ```
//!
//! [`render::Scene`]: crate::render::Scene

pub mod assets;
mod build;
mod bundled;
mod desc;
pub mod gltf;
mod source;
mod transform;

pub use assets::AssetRoot;
pub use build::{build, build_imported, import_files, triangle_count, BuildLimits, Imports};
pub use bundled::{
    bundled, bundled_asset, bundled_reference, BundledReference, BUNDLED, BUNDLED_ASSETS,
    REFERENCES,
};
pub use desc::*;
pub use source::{Loaded, SceneSource};

/// Why a scene was rejected, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{message}", if path.is_empty() { String::new() } else { format!("{path}: ") })]
pub struct SceneError {
    /// JSON pointer of the offending value ("" for the whole document).
    pub path: String,
    pub message: String,
    pub kind: SceneErrorKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneErrorKind {
    /// Malformed JSON, a wrong type, an unknown key, a bad value.
    Invalid,
    /// Well-formed but asks for something not built (yet).
    Unsupported,
    /// Over a configured limit (triangles, resolution).
    TooLarge,
    /// Names a bundled scene that does not exist.
    Unknown,
}

impl SceneError {
    pub fn invalid(path: impl Into<String>, message: impl Into<String>) -> Self {
        SceneError {
            path: path.into(),
            message: message.into(),
            kind: SceneErrorKind::Invalid,
        }
    }
    pub fn unsupported(path: impl Into<String>, message: impl Into<String>) -> Self {
        SceneError {
            path: path.into(),
            message: message.into(),
            kind: SceneErrorKind::Unsupported,
        }
    }
    pub fn too_large(path: impl Into<String>, message: impl Into<String>) -> Self {
        SceneError {
            path: path.into(),
            message: message.into(),
            kind: SceneErrorKind::TooLarge,
        }
    }
    pub fn unknown(path: impl Into<String>, message: impl Into<String>) -> Self {
        SceneError {
            path: path.into(),
            message: message.into(),
            kind: SceneErrorKind::Unknown,
        }
    }
    /// The same error under a parent pointer (e.g. `/scene`).
    pub fn under(mut self, prefix: &str) -> Self {
        self.path = format!("{prefix}{}", self.path);
        self
    }
}

/// Parses and builds in one step.
pub fn load_str(text: &str, limits: &BuildLimits) -> Result<crate::render::Scene, SceneError> {
    let desc = parse_str(text)?;
    let imports = import_files(&desc, limits)?;
    build_imported(&desc, imports)
}

/// Parses a scene from JSON text.
///
/// The text is read straight into the typed description: shapes, materials
/// and lights are first taken as raw slices of the text, then each is read
/// by its `type`. A mesh (which can be millions of numbers) goes from the
/// text to its arrays directly; the small objects go through a
/// `serde_json::Value` so that an error deep inside one still carries its
/// full JSON pointer.
pub fn parse_str(text: &str) -> Result<SceneDesc, SceneError> {
    use serde_json::value::RawValue;
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Raw<'a> {
        #[serde(default)]
        camera: Option<CameraDesc>,
        #[serde(default, borrow)]
        materials: std::collections::BTreeMap<String, &'a RawValue>,
        #[serde(default, borrow)]
        shapes: Vec<&'a RawValue>,
        #[serde(default, borrow)]
        lights: Vec<&'a RawValue>,
    }
    let de = &mut serde_json::Deserializer::from_str(text);
    let raw: Raw = serde_path_to_error::deserialize(de).map_err(from_serde)?;
    let value = |raw: &RawValue, path: &str| -> Result<serde_json::Value, SceneError> {
        serde_json::from_str(raw.get()).map_err(|e| SceneError::invalid(path, e.to_string()))
    };
    let mut materials = std::collections::BTreeMap::new();
    for (name, r) in &raw.materials {
        let path = format!("/materials/{}", name.replace('~', "~0").replace('/', "~1"));
        let v = value(r, &path)?;
        let body = untag(v.clone());
        let m = match tag(&v, &path, &MATERIAL_TYPES)? {
            "diffuse" => MaterialDesc::Diffuse(typed(&body, &path)?),
            "conductor" => MaterialDesc::Conductor(typed(&body, &path)?),
            "dielectric" => MaterialDesc::Dielectric(typed(&body, &path)?),
            _ => MaterialDesc::Principled(typed(&body, &path)?),
        };
        materials.insert(name.clone(), m);
    }
    let mut shapes = Vec::with_capacity(raw.shapes.len());
    for (i, r) in raw.shapes.iter().enumerate() {
        let path = format!("/shapes/{i}");
        let kinds = ["quad", "cube", "disk", "sphere", "mesh", "gltf"];
        if shape_type(r.get()).as_deref() == Some("mesh") {
            shapes.push(ShapeDesc::Mesh(mesh_from_text(r.get(), &path)?));
            continue;
        }
        let v = value(r, &path)?;
        let body = untag(v.clone());
        shapes.push(match tag(&v, &path, &kinds)? {
            "quad" => ShapeDesc::Quad(typed(&body, &path)?),
            "cube" => ShapeDesc::Cube(typed(&body, &path)?),
            "disk" => ShapeDesc::Disk(typed(&body, &path)?),
            "sphere" => ShapeDesc::Sphere(typed(&body, &path)?),
            "mesh" => ShapeDesc::Mesh(typed(&body, &path)?),
            _ => ShapeDesc::Gltf(typed(&body, &path)?),
        });
    }
    let mut lights = Vec::with_capacity(raw.lights.len());
    for (i, r) in raw.lights.iter().enumerate() {
        let path = format!("/lights/{i}");
        let v = value(r, &path)?;
        let body = untag(v.clone());
        lights.push(match tag(&v, &path, &["point", "environment"])? {
            "point" => LightDesc::Point(typed(&body, &path)?),
            _ => LightDesc::Environment(typed(&body, &path)?),
        });
    }
    let desc = SceneDesc {
        camera: raw.camera,
        materials,
        shapes,
        lights,
    };
    desc.validate()?;
    Ok(desc)
}

/// Parses a scene from an already-parsed JSON value (for scenes made in
/// code, e.g. tests; requests and files go through [`parse_str`]).
pub fn parse_value(value: &serde_json::Value) -> Result<SceneDesc, SceneError> {
    parse_str(&value.to_string())
}

/// The `type` string of an object's text, if it has one (other keys are
/// skipped without being built).
fn shape_type(text: &str) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Tagged {
        #[serde(rename = "type")]
        kind: Option<String>,
    }
    if let Some(kind) = leading_type(text) {
        return Some(kind.to_owned());
    }
    if !text.trim_start().starts_with('{') {
        return None;
    }
    serde_json::from_str::<Tagged>(text).ok()?.kind
}

/// The `type` of an object that names it first, as scenes usually do, read
/// without scanning the rest: a mesh's text is mostly its millions of
/// numbers, and skipping them was 9% of loading a 1.31M-triangle mesh box.
/// `text` is valid JSON (a slice the document's parse cut out), so only
/// JSON whitespace can lie between its tokens. A key or value with escapes
/// is left to the full parse.
fn leading_type(text: &str) -> Option<&str> {
    let rest = text.trim_start().strip_prefix('{')?.trim_start();
    let rest = rest.strip_prefix("\"type\"")?.trim_start();
    let rest = rest.strip_prefix(':')?.trim_start().strip_prefix('"')?;
    let kind = &rest[..rest.find('"')?];
    (!kind.contains('\\')).then_some(kind)
}

/// A `mesh` shape read from its text straight into its arrays.
fn mesh_from_text(text: &str, path: &str) -> Result<MeshShape, SceneError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Wire {
        #[serde(rename = "type")]
        _kind: serde::de::IgnoredAny,
        material: Option<String>,
        emission: Option<Color>,
        positions: Vec<[f64; 3]>,
        indices: Vec<[u32; 3]>,
        normals: Option<Vec<[f64; 3]>>,
        #[serde(default)]
        transform: Option<serde_json::Value>,
    }
    let de = &mut serde_json::Deserializer::from_str(text);
    let w: Wire = serde_path_to_error::deserialize(de).map_err(|e| from_serde(e).under(path))?;
    Ok(MeshShape {
        material: w.material,
        emission: w.emission,
        positions: w.positions,
        indices: w.indices,
        normals: w.normals,
        transform: w.transform,
    })
}

/// The `type` of a tagged object, checked against the known kinds.
fn tag(
    v: &serde_json::Value,
    path: &str,
    kinds: &[&'static str],
) -> Result<&'static str, SceneError> {
    let Some(obj) = v.as_object() else {
        return Err(SceneError::invalid(
            path,
            "expected an object with a \"type\"",
        ));
    };
    let Some(t) = obj.get("type") else {
        return Err(SceneError::invalid(
            path,
            format!("missing \"type\" (one of {})", kinds.join(", ")),
        ));
    };
    let t = t.as_str().unwrap_or("");
    kinds.iter().copied().find(|k| *k == t).ok_or_else(|| {
        SceneError::invalid(
            format!("{path}/type"),
            format!(
                "unknown type {:?}, expected one of {}",
                v["type"],
                kinds.join(", ")
            ),
        )
    })
}

/// The object without its `type`.
fn untag(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("type");
    }
    v
}

/// Deserializes `v` (found at `path`), with the full pointer in errors.
fn typed<T: serde::de::DeserializeOwned>(
    v: &serde_json::Value,
    path: &str,
) -> Result<T, SceneError> {
    serde_path_to_error::deserialize(v).map_err(|e| from_serde(e).under(path))
}

fn from_serde(e: serde_path_to_error::Error<serde_json::Error>) -> SceneError {
    // Bad JSON is the document's fault, wherever the reader stopped (the
    // message gives the line and column).
    if e.inner().is_syntax() || e.inner().is_eof() {
        return SceneError::invalid("", e.into_inner().to_string());
    }
    let pointer = pointer_of(e.path());
    SceneError::invalid(pointer, e.inner().to_string())
}

/// A serde path as a JSON pointer (RFC 6901).
pub fn pointer_of(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out.push_str(&format!("/{index}")),
            Segment::Map { key } => {
                out.push('/');
                out.push_str(&key.replace('~', "~0").replace('/', "~1"));
            }
            Segment::Enum { .. } | Segment::Unknown => {}
        }
    }
    out
}

#[cfg(test)]
mod tests;
