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

mod build;
mod bundled;
mod desc;
mod transform;

pub use build::{build, triangle_count, BuildLimits};
pub use bundled::{bundled, bundled_reference, BundledReference, BUNDLED, REFERENCES};
pub use desc::*;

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
    /// The same error under a parent pointer (e.g. `/scene`).
    pub fn under(mut self, prefix: &str) -> Self {
        self.path = format!("{prefix}{}", self.path);
        self
    }
}

/// Parses and builds in one step.
pub fn load_str(text: &str, limits: &BuildLimits) -> Result<crate::render::Scene, SceneError> {
    build(&parse_str(text)?, limits)
}

/// Parses a scene from JSON text.
pub fn parse_str(text: &str) -> Result<SceneDesc, SceneError> {
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| SceneError::invalid("", e.to_string()))?;
    parse_value(&value)
}

/// Parses a scene from an already-parsed JSON value.
///
/// Tagged objects (shapes, materials, lights) are read in two steps — the
/// `type`, then the fields of that type — so that an error deep inside one
/// still carries its full JSON pointer.
pub fn parse_value(value: &serde_json::Value) -> Result<SceneDesc, SceneError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Raw {
        camera: CameraDesc,
        #[serde(default)]
        materials: std::collections::BTreeMap<String, serde_json::Value>,
        #[serde(default)]
        shapes: Vec<serde_json::Value>,
        #[serde(default)]
        lights: Vec<serde_json::Value>,
    }
    let raw: Raw = typed(value, "")?;
    let mut materials = std::collections::BTreeMap::new();
    for (name, v) in &raw.materials {
        let path = format!("/materials/{}", name.replace('~', "~0").replace('/', "~1"));
        let body = untag(v);
        let m = match tag(v, &path, &MATERIAL_TYPES)? {
            "diffuse" => MaterialDesc::Diffuse(typed(&body, &path)?),
            "conductor" => MaterialDesc::Conductor(typed(&body, &path)?),
            "dielectric" => MaterialDesc::Dielectric(typed(&body, &path)?),
            _ => MaterialDesc::Principled(typed(&body, &path)?),
        };
        materials.insert(name.clone(), m);
    }
    let mut shapes = Vec::with_capacity(raw.shapes.len());
    for (i, v) in raw.shapes.iter().enumerate() {
        let path = format!("/shapes/{i}");
        let body = untag(v);
        shapes.push(
            match tag(
                v,
                &path,
                &["quad", "cube", "disk", "sphere", "mesh", "gltf"],
            )? {
                "quad" => ShapeDesc::Quad(typed(&body, &path)?),
                "cube" => ShapeDesc::Cube(typed(&body, &path)?),
                "disk" => ShapeDesc::Disk(typed(&body, &path)?),
                "sphere" => ShapeDesc::Sphere(typed(&body, &path)?),
                "mesh" => ShapeDesc::Mesh(typed(&body, &path)?),
                _ => ShapeDesc::Gltf(typed(&body, &path)?),
            },
        );
    }
    let mut lights = Vec::with_capacity(raw.lights.len());
    for (i, v) in raw.lights.iter().enumerate() {
        let path = format!("/lights/{i}");
        lights.push(match tag(v, &path, &["point", "environment"])? {
            "point" => LightDesc::Point(typed(&untag(v), &path)?),
            _ => LightDesc::Environment(typed(&untag(v), &path)?),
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
fn untag(v: &serde_json::Value) -> serde_json::Value {
    let mut v = v.clone();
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
