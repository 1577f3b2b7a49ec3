//! Where a scene comes from, decided once: a bundled scene by name, an
//! inline scene (the JSON of a request or of a stored job), or a file (the
//! command line). [`SceneSource::load`] parses it and imports its files
//! once; the [`Loaded`] scene is then built without reading anything again.

use super::build::{build_imported, import_files, Imports};
use super::{parse_str, AssetRoot, BuildLimits, SceneDesc, SceneError};
use std::path::PathBuf;

/// Where a scene comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SceneSource {
    /// A bundled scene (`scenes/`), by name; it reads the bundled files.
    Bundled(&'static str),
    /// Scene JSON given inline (a request's `scene` object); its files are
    /// read from the asset folder the caller names.
    Inline(String),
    /// A scene file; its files are read from the file's folder.
    File(PathBuf),
}

/// The names of the bundled scenes, for messages.
fn bundled_names() -> String {
    super::BUNDLED
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

fn bundled_by_name(name: &str) -> Option<&'static str> {
    super::BUNDLED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(n, _)| *n)
}

impl SceneSource {
    /// A request's `scene` (or a stored job's), as JSON text: a string
    /// names a bundled scene, an object is the scene itself. Errors point
    /// inside that value ("" is the value itself).
    pub fn from_json(text: &str) -> Result<SceneSource, SceneError> {
        let t = text.trim_start();
        if t.starts_with('"') {
            let name: String =
                serde_json::from_str(t).map_err(|e| SceneError::invalid("", e.to_string()))?;
            return bundled_by_name(&name)
                .map(SceneSource::Bundled)
                .ok_or_else(|| {
                    SceneError::unknown(
                        "",
                        format!(
                            "no bundled scene named {name:?} (bundled: {}); see GET /v1/scenes",
                            bundled_names()
                        ),
                    )
                });
        }
        if t.starts_with('{') {
            return Ok(SceneSource::Inline(text.to_string()));
        }
        Err(SceneError::invalid(
            "",
            "expected a scene object or the name of a bundled scene",
        ))
    }

    /// A command-line argument: a scene file if one exists at that path,
    /// else the name of a bundled scene.
    pub fn from_arg(arg: &str) -> Result<SceneSource, SceneError> {
        let path = std::path::Path::new(arg);
        if path.exists() {
            return Ok(SceneSource::File(path.to_path_buf()));
        }
        bundled_by_name(arg)
            .map(SceneSource::Bundled)
            .ok_or_else(|| {
                SceneError::unknown(
                    "",
                    format!(
                        "{arg}: no such file, and no bundled scene of that name (bundled: {})",
                        bundled_names()
                    ),
                )
            })
    }

    /// The bundled scene's name, if this is one.
    pub fn bundled_name(&self) -> Option<&'static str> {
        match self {
            SceneSource::Bundled(n) => Some(n),
            _ => None,
        }
    }

    /// What the store keeps: the request's `scene` as JSON text.
    pub fn to_json(&self) -> String {
        match self {
            SceneSource::Bundled(n) => serde_json::to_string(n).unwrap_or_default(),
            SceneSource::Inline(text) => text.clone(),
            SceneSource::File(p) => serde_json::to_string(&p.to_string_lossy()).unwrap_or_default(),
        }
    }

    /// A name for messages: the file, `bundled scene NAME`, or `inline scene`.
    pub fn label(&self) -> String {
        match self {
            SceneSource::Bundled(n) => format!("bundled scene {n}"),
            SceneSource::Inline(_) => "inline scene".into(),
            SceneSource::File(p) => p.display().to_string(),
        }
    }

    /// The scene's JSON text.
    pub fn text(&self) -> Result<std::borrow::Cow<'_, str>, SceneError> {
        match self {
            SceneSource::Bundled(n) => super::bundled(n)
                .map(std::borrow::Cow::Borrowed)
                .ok_or_else(|| SceneError::unknown("", format!("no bundled scene named {n:?}"))),
            SceneSource::Inline(text) => Ok(std::borrow::Cow::Borrowed(text)),
            SceneSource::File(p) => std::fs::read_to_string(p)
                .map(std::borrow::Cow::Owned)
                .map_err(|e| SceneError::invalid("", format!("cannot read {}: {e}", p.display()))),
        }
    }

    /// The limits with the folder this source reads its files from: the
    /// bundled files, the file's folder, or (inline) the one in `limits`.
    pub fn limits(&self, limits: &BuildLimits) -> BuildLimits {
        let root = match self {
            SceneSource::Bundled(_) => Some(AssetRoot::bundled()),
            SceneSource::Inline(_) => limits.asset_root.clone(),
            SceneSource::File(p) => {
                let dir = p
                    .parent()
                    .filter(|d| !d.as_os_str().is_empty())
                    .unwrap_or(std::path::Path::new("."));
                Some(AssetRoot::new(dir))
            }
        };
        BuildLimits {
            asset_root: root,
            ..limits.clone()
        }
    }

    /// Parses the scene and imports its files, once.
    pub fn load(&self, limits: &BuildLimits) -> Result<Loaded, SceneError> {
        let desc = parse_str(&self.text()?)?;
        let imports = import_files(&desc, &self.limits(limits))?;
        Ok(Loaded { desc, imports })
    }
}

/// A parsed, validated scene with its files imported: ready to build.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub desc: SceneDesc,
    imports: Imports,
}

impl Loaded {
    /// Builds the render scene (no file is read again).
    pub fn build(self) -> Result<crate::render::Scene, SceneError> {
        build_imported(&self.desc, self.imports)
    }

    /// How many point lights the scene has (only light sampling reaches them).
    pub fn point_lights(&self) -> usize {
        self.desc
            .lights
            .iter()
            .filter(|l| matches!(l, super::LightDesc::Point(_)))
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_name_or_an_object_is_decided_here() {
        assert_eq!(
            SceneSource::from_json("\"cornell-box\"").unwrap(),
            SceneSource::Bundled("cornell-box")
        );
        let e = SceneSource::from_json("\"nope\"").unwrap_err();
        assert_eq!(e.kind, super::super::SceneErrorKind::Unknown);
        assert!(e.message.contains("cornell-box"), "{e}");
        assert!(matches!(
            SceneSource::from_json(" {\"shapes\": []}").unwrap(),
            SceneSource::Inline(_)
        ));
        assert!(SceneSource::from_json("[1]").is_err());
        assert!(SceneSource::from_json("3").is_err());
    }

    #[test]
    fn a_bundled_scene_loads_and_builds_from_the_bundled_files() {
        let loaded = SceneSource::Bundled("showcase")
            .load(&BuildLimits::default())
            .unwrap();
        let scene = loaded.build().unwrap();
        assert!(!scene.tris.is_empty());
    }
}
