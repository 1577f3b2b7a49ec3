//! Serde types of the scene JSON, and the checks that need no building.

use super::transform::parse_transform;
use super::SceneError;
use glam::{DMat3, DMat4, DVec3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SceneDesc {
    /// May be left out when a glTF file brings a camera: the first one in
    /// the scene graph of the first `gltf` shape that has one is used.
    #[serde(default)]
    pub camera: Option<CameraDesc>,
    #[serde(default)]
    pub materials: BTreeMap<String, MaterialDesc>,
    #[serde(default)]
    pub shapes: Vec<ShapeDesc>,
    #[serde(default)]
    pub lights: Vec<LightDesc>,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum CameraType {
    Perspective,
    Orthographic,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDesc {
    #[serde(rename = "type")]
    pub kind: CameraType,
    pub from: [f64; 3],
    pub to: [f64; 3],
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Perspective: vertical field of view in degrees.
    pub fov: Option<f64>,
    /// Orthographic: width and height of the view in world units.
    pub extent: Option<[f64; 2]>,
    #[serde(default = "default_resolution")]
    pub resolution: [u32; 2],
}

fn default_up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}
fn default_resolution() -> [u32; 2] {
    [256, 256]
}

/// A linear RGB colour: `[r, g, b]` or one number for grey.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(untagged, expecting = "a colour: [r, g, b] or one number")]
pub enum Color {
    Grey(f64),
    Rgb([f64; 3]),
}

impl Color {
    pub fn rgb(self) -> [f64; 3] {
        match self {
            Color::Grey(v) => [v; 3],
            Color::Rgb(c) => c,
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum MaterialDesc {
    Diffuse(DiffuseDesc),
    Conductor(ConductorDesc),
    Dielectric(DielectricDesc),
    Principled(PrincipledDesc),
}

/// The material types, as the `type` key names them.
pub const MATERIAL_TYPES: [&str; 4] = ["diffuse", "conductor", "dielectric", "principled"];

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DiffuseDesc {
    pub albedo: Color,
}

/// A metal: a mirror (`roughness` 0) or a rough GGX reflector (α =
/// roughness²). Its Fresnel term is one of `specular` (a Schlick F0 colour),
/// `eta` + `k` (complex index per channel) or `metal` (a named preset);
/// without any, `specular` 1: a perfect mirror.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ConductorDesc {
    #[serde(default)]
    pub roughness: f64,
    pub specular: Option<Color>,
    pub eta: Option<Color>,
    pub k: Option<Color>,
    pub metal: Option<Metal>,
    /// Reflect on both sides (default: front only, like glTF without
    /// `doubleSided`).
    #[serde(default)]
    pub two_sided: bool,
}

/// Named conductors: RGB fits of their measured complex index.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Metal {
    Gold,
    Silver,
    Copper,
    Aluminium,
}

impl Metal {
    /// (η, k) per RGB channel.
    pub fn eta_k(self) -> ([f64; 3], [f64; 3]) {
        match self {
            Metal::Gold => ([0.18299, 0.42108, 1.37340], [3.42420, 2.34590, 1.77040]),
            Metal::Silver => ([0.15943, 0.14512, 0.13547], [3.92910, 3.19000, 2.38080]),
            Metal::Copper => ([0.27105, 0.67693, 1.31640], [3.60920, 2.62480, 2.29210]),
            Metal::Aluminium => ([1.34560, 0.96521, 0.61722], [7.47460, 6.39950, 5.30310]),
        }
    }
}

/// Smooth glass (two-sided): `ior` is the index inside relative to the
/// side the surface's normal points to.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DielectricDesc {
    #[serde(default = "default_ior")]
    pub ior: f64,
}

fn default_ior() -> f64 {
    1.5
}

/// glTF 2.0 metallic-roughness, with glTF's defaults (1, 1, 1).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PrincipledDesc {
    #[serde(default = "default_one_color")]
    pub base_color: Color,
    #[serde(default = "default_one")]
    pub metallic: f64,
    /// Perceptual roughness: α = roughness².
    #[serde(default = "default_one")]
    pub roughness: f64,
    #[serde(default)]
    pub two_sided: bool,
}

fn default_one() -> f64 {
    1.0
}
fn default_one_color() -> Color {
    Color::Grey(1.0)
}

/// The fields every shape has.
#[derive(Clone, Debug, Deserialize, Serialize, Default)]
pub struct Surface {
    pub material: Option<String>,
    pub emission: Option<Color>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BasicShape {
    pub material: Option<String>,
    pub emission: Option<Color>,
    #[serde(default)]
    pub transform: Option<serde_json::Value>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SphereShape {
    pub material: Option<String>,
    pub emission: Option<Color>,
    pub center: [f64; 3],
    pub radius: f64,
    #[serde(default)]
    pub flip_normals: bool,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MeshShape {
    pub material: Option<String>,
    pub emission: Option<Color>,
    pub positions: Vec<[f64; 3]>,
    pub indices: Vec<[u32; 3]>,
    pub normals: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    pub transform: Option<serde_json::Value>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GltfShape {
    pub file: String,
    pub material: Option<String>,
    pub emission: Option<Color>,
    #[serde(default)]
    pub transform: Option<serde_json::Value>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ShapeDesc {
    Quad(BasicShape),
    Cube(BasicShape),
    Disk(BasicShape),
    Sphere(SphereShape),
    Mesh(MeshShape),
    Gltf(GltfShape),
}

impl ShapeDesc {
    pub fn surface(&self) -> Surface {
        let (material, emission) = match self {
            ShapeDesc::Quad(s) | ShapeDesc::Cube(s) | ShapeDesc::Disk(s) => {
                (&s.material, s.emission)
            }
            ShapeDesc::Sphere(s) => (&s.material, s.emission),
            ShapeDesc::Mesh(s) => (&s.material, s.emission),
            ShapeDesc::Gltf(s) => (&s.material, s.emission),
        };
        Surface {
            material: material.clone(),
            emission,
        }
    }

    pub fn transform_value(&self) -> Option<&serde_json::Value> {
        match self {
            ShapeDesc::Quad(s) | ShapeDesc::Cube(s) | ShapeDesc::Disk(s) => s.transform.as_ref(),
            ShapeDesc::Mesh(s) => s.transform.as_ref(),
            ShapeDesc::Gltf(s) => s.transform.as_ref(),
            ShapeDesc::Sphere(_) => None,
        }
    }

    /// The shape's transform (identity when absent), checked.
    pub fn transform(&self, path: &str) -> Result<DMat4, SceneError> {
        match self.transform_value() {
            Some(v) => parse_transform(v, &format!("{path}/transform")),
            None => Ok(DMat4::IDENTITY),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum LightDesc {
    Point(PointLightDesc),
    Environment(EnvironmentDesc),
}

/// A point light; intensity in W/sr.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PointLightDesc {
    pub position: [f64; 3],
    pub intensity: Color,
}

/// The light of every direction that escapes the scene: a constant
/// `radiance`, or an equirectangular HDR map (`file`, .exr or .hdr, +Y up;
/// see [`crate::render::envmap`] for the mapping) times `scale`, turned by
/// `transform` (a rotation).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentDesc {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radiance: Option<Color>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transform: Option<serde_json::Value>,
}

impl EnvironmentDesc {
    /// The map's rotation from its frame to the world (identity when
    /// absent); `path` is the light's JSON pointer. Anything but a rotation
    /// — a scale, a shear, a mirror, a translation — is refused.
    pub fn rotation(&self, path: &str) -> Result<DMat3, SceneError> {
        let Some(v) = &self.transform else {
            return Ok(DMat3::IDENTITY);
        };
        let tp = format!("{path}/transform");
        let m = parse_transform(v, &tp)?;
        let not = |why: &str| {
            SceneError::invalid(
                &tp,
                format!("an environment map's transform must be a rotation: {why}"),
            )
        };
        if m.w_axis.truncate() != DVec3::ZERO {
            return Err(not(
                "it has a translation (the map is at infinity: only its orientation counts)",
            ));
        }
        let r = DMat3::from_mat4(m);
        let gram = r.transpose() * r;
        let off = (gram - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, x| a.max(x.abs()));
        if off > 1e-5 {
            return Err(not("it scales or shears"));
        }
        if r.determinant() < 0.0 {
            return Err(not("it mirrors"));
        }
        // Orthonormalize what the JSON's digits left slightly off.
        let x = r.x_axis.normalize();
        let y = (r.y_axis - x * x.dot(r.y_axis)).normalize();
        Ok(DMat3::from_cols(x, y, x.cross(y)))
    }
}

fn validate_environment(env: &EnvironmentDesc, path: &str) -> Result<(), SceneError> {
    match (&env.radiance, &env.file) {
        (Some(_), Some(_)) => {
            return Err(SceneError::invalid(
                format!("{path}/file"),
                "give radiance (a constant sky) or file (a map), not both",
            ))
        }
        (None, None) => {
            return Err(SceneError::invalid(
                path,
                "an environment needs radiance (a constant sky) or file (an .exr or .hdr map)",
            ))
        }
        (Some(radiance), None) => {
            color(*radiance, &format!("{path}/radiance"), "radiance")?;
            for (key, given) in [
                ("scale", env.scale.is_some()),
                ("transform", env.transform.is_some()),
            ] {
                if given {
                    return Err(SceneError::invalid(
                        format!("{path}/{key}"),
                        format!("{key} applies to a map (file); a constant radiance takes none"),
                    ));
                }
            }
        }
        (None, Some(file)) => {
            let fp = format!("{path}/file");
            super::assets::check_relative(file).map_err(|e| SceneError::invalid(&fp, e.0))?;
            if crate::render::envmap::Format::of_name(file).is_none() {
                return Err(SceneError::invalid(
                    fp,
                    format!("{file:?} is not an .exr or .hdr file"),
                ));
            }
            if let Some(s) = env.scale {
                if !(s.is_finite() && s >= 0.0) {
                    return Err(SceneError::invalid(
                        format!("{path}/scale"),
                        format!("scale must be a finite number ≥ 0, got {s}"),
                    ));
                }
            }
            env.rotation(path)?;
        }
    }
    Ok(())
}

fn finite3(v: [f64; 3], path: &str) -> Result<DVec3, SceneError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(DVec3::from_array(v))
    } else {
        Err(SceneError::invalid(path, "must be finite numbers"))
    }
}

/// A colour in [0, 1] per channel.
fn unit_color(c: Color, path: &str, what: &str, why: &str) -> Result<[f64; 3], SceneError> {
    let a = color(c, path, what)?;
    if a.iter().any(|&x| x > 1.0) {
        return Err(SceneError::invalid(
            path,
            format!("{what} must be at most 1 ({why})"),
        ));
    }
    Ok(a)
}

/// A number in [0, 1].
fn unit(v: f64, path: &str, what: &str) -> Result<(), SceneError> {
    if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
        return Err(SceneError::invalid(
            path,
            format!("{what} must be between 0 and 1, got {v}"),
        ));
    }
    Ok(())
}

fn validate_material(m: &MaterialDesc, path: &str) -> Result<(), SceneError> {
    match m {
        MaterialDesc::Diffuse(DiffuseDesc { albedo }) => {
            unit_color(
                *albedo,
                &format!("{path}/albedo"),
                "albedo",
                "a diffuse surface cannot reflect more than it receives",
            )?;
        }
        MaterialDesc::Conductor(c) => {
            unit(c.roughness, &format!("{path}/roughness"), "roughness")?;
            let given: Vec<&str> = [
                ("specular", c.specular.is_some()),
                ("eta", c.eta.is_some() || c.k.is_some()),
                ("metal", c.metal.is_some()),
            ]
            .into_iter()
            .filter_map(|(k, on)| on.then_some(k))
            .collect();
            if given.len() > 1 {
                let second = if given[1] == "eta" && c.eta.is_none() {
                    "k"
                } else {
                    given[1]
                };
                return Err(SceneError::invalid(
                    format!("{path}/{second}"),
                    format!(
                        "give one Fresnel model: specular (Schlick F0), eta and k, or metal; got {}",
                        given.join(" and ")
                    ),
                ));
            }
            if let Some(s) = c.specular {
                unit_color(
                    s,
                    &format!("{path}/specular"),
                    "specular",
                    "it is a reflectance",
                )?;
            }
            match (c.eta, c.k) {
                (Some(eta), Some(k)) => {
                    let e = color(eta, &format!("{path}/eta"), "eta")?;
                    if e.iter().any(|&x| x <= 0.0) {
                        return Err(SceneError::invalid(
                            format!("{path}/eta"),
                            "eta must be positive",
                        ));
                    }
                    color(k, &format!("{path}/k"), "k")?;
                }
                (Some(_), None) => {
                    return Err(SceneError::invalid(
                        path,
                        "eta needs k (the imaginary part of the index) too",
                    ))
                }
                (None, Some(_)) => {
                    return Err(SceneError::invalid(
                        path,
                        "k needs eta (the real part of the index) too",
                    ))
                }
                (None, None) => {}
            }
        }
        MaterialDesc::Dielectric(d) => {
            if !(d.ior.is_finite() && d.ior > 0.0) {
                return Err(SceneError::invalid(
                    format!("{path}/ior"),
                    format!("ior must be a positive number, got {}", d.ior),
                ));
            }
        }
        MaterialDesc::Principled(p) => {
            unit_color(
                p.base_color,
                &format!("{path}/base_color"),
                "base_color",
                "it is a reflectance",
            )?;
            unit(p.metallic, &format!("{path}/metallic"), "metallic")?;
            unit(p.roughness, &format!("{path}/roughness"), "roughness")?;
        }
    }
    Ok(())
}

fn color(c: Color, path: &str, what: &str) -> Result<[f64; 3], SceneError> {
    let rgb = c.rgb();
    if rgb.iter().any(|x| !x.is_finite() || *x < 0.0) {
        return Err(SceneError::invalid(
            path,
            format!("{what} must be finite and non-negative"),
        ));
    }
    Ok(rgb)
}

impl SceneDesc {
    /// Checks everything that can be checked without building geometry.
    pub fn validate(&self) -> Result<(), SceneError> {
        self.validate_camera()?;
        for (name, m) in &self.materials {
            let path = format!("/materials/{}", name.replace('~', "~0").replace('/', "~1"));
            validate_material(m, &path)?;
        }
        for (i, shape) in self.shapes.iter().enumerate() {
            let path = format!("/shapes/{i}");
            let surface = shape.surface();
            if let Some(name) = &surface.material {
                if !self.materials.contains_key(name) {
                    let known: Vec<&str> = self.materials.keys().map(|s| s.as_str()).collect();
                    return Err(SceneError::invalid(
                        format!("{path}/material"),
                        format!(
                            "no material named {name:?} (materials: {})",
                            if known.is_empty() {
                                "none".into()
                            } else {
                                known.join(", ")
                            }
                        ),
                    ));
                }
            }
            if let Some(e) = surface.emission {
                color(e, &format!("{path}/emission"), "emission")?;
            }
            shape.transform(&path)?;
            match shape {
                ShapeDesc::Sphere(s) => {
                    finite3(s.center, &format!("{path}/center"))?;
                    if !(s.radius.is_finite() && s.radius > 0.0) {
                        return Err(SceneError::invalid(
                            format!("{path}/radius"),
                            format!("radius must be positive, got {}", s.radius),
                        ));
                    }
                }
                ShapeDesc::Mesh(m) => {
                    for (j, p) in m.positions.iter().enumerate() {
                        finite3(*p, &format!("{path}/positions/{j}"))?;
                    }
                    let n = m.positions.len() as u32;
                    for (j, t) in m.indices.iter().enumerate() {
                        for (k, &ix) in t.iter().enumerate() {
                            if ix >= n {
                                return Err(SceneError::invalid(
                                    format!("{path}/indices/{j}/{k}"),
                                    format!(
                                        "index {ix} is out of range: the mesh has {n} positions"
                                    ),
                                ));
                            }
                        }
                    }
                    if let Some(normals) = &m.normals {
                        if normals.len() != m.positions.len() {
                            return Err(SceneError::invalid(
                                format!("{path}/normals"),
                                format!(
                                    "{} normals for {} positions: give one per position",
                                    normals.len(),
                                    n
                                ),
                            ));
                        }
                        for (j, v) in normals.iter().enumerate() {
                            finite3(*v, &format!("{path}/normals/{j}"))?;
                        }
                    }
                }
                ShapeDesc::Gltf(g) => {
                    let fp = format!("{path}/file");
                    super::assets::check_relative(&g.file)
                        .map_err(|e| SceneError::invalid(&fp, e.0))?;
                    let lower = g.file.to_ascii_lowercase();
                    if !(lower.ends_with(".gltf") || lower.ends_with(".glb")) {
                        return Err(SceneError::invalid(
                            fp,
                            format!("{:?} is not a .gltf or .glb file", g.file),
                        ));
                    }
                }
                ShapeDesc::Quad(_) | ShapeDesc::Cube(_) | ShapeDesc::Disk(_) => {}
            }
        }
        let mut envs = 0;
        for (i, light) in self.lights.iter().enumerate() {
            let path = format!("/lights/{i}");
            match light {
                LightDesc::Point(PointLightDesc {
                    position,
                    intensity,
                }) => {
                    finite3(*position, &format!("{path}/position"))?;
                    color(*intensity, &format!("{path}/intensity"), "intensity")?;
                }
                LightDesc::Environment(env) => {
                    validate_environment(env, &path)?;
                    envs += 1;
                    if envs > 1 {
                        return Err(SceneError::invalid(
                            path,
                            "only one environment light is allowed",
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// The resolution the scene asks for: its camera's, else the default.
    pub fn resolution(&self) -> [u32; 2] {
        self.camera
            .as_ref()
            .map_or_else(default_resolution, |c| c.resolution)
    }

    fn validate_camera(&self) -> Result<(), SceneError> {
        let Some(c) = &self.camera else {
            if self.shapes.iter().any(|s| matches!(s, ShapeDesc::Gltf(_))) {
                return Ok(()); // the glTF file's camera, checked when built
            }
            return Err(SceneError::invalid(
                "",
                "missing field `camera` (only a scene with a gltf shape may leave it out, to use the file's camera)",
            ));
        };
        let from = finite3(c.from, "/camera/from")?;
        let to = finite3(c.to, "/camera/to")?;
        let up = finite3(c.up, "/camera/up")?;
        let forward = to - from;
        if forward.length() <= 1e-12 * from.length().max(to.length()).max(f64::MIN_POSITIVE)
            || forward.length() == 0.0
        {
            return Err(SceneError::invalid(
                "/camera/to",
                "camera `to` must differ from `from`",
            ));
        }
        if up.length() == 0.0 || forward.normalize().cross(up.normalize()).length() < 1e-6 {
            return Err(SceneError::invalid(
                "/camera/up",
                "camera `up` must not be zero or parallel to the view direction",
            ));
        }
        let [w, h] = c.resolution;
        if w == 0 || h == 0 {
            return Err(SceneError::invalid(
                "/camera/resolution",
                format!("resolution must be positive, got [{w}, {h}]"),
            ));
        }
        match c.kind {
            CameraType::Perspective => {
                if c.extent.is_some() {
                    return Err(SceneError::invalid(
                        "/camera/extent",
                        "extent is for orthographic cameras; a perspective camera takes fov",
                    ));
                }
                let Some(fov) = c.fov else {
                    return Err(SceneError::invalid(
                        "/camera",
                        "a perspective camera needs fov (vertical field of view, degrees)",
                    ));
                };
                if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
                    return Err(SceneError::invalid(
                        "/camera/fov",
                        format!("fov must be between 0 and 180 degrees, got {fov}"),
                    ));
                }
            }
            CameraType::Orthographic => {
                if c.fov.is_some() {
                    return Err(SceneError::invalid(
                        "/camera/fov",
                        "fov is for perspective cameras; an orthographic camera takes extent",
                    ));
                }
                let Some([ew, eh]) = c.extent else {
                    return Err(SceneError::invalid(
                        "/camera",
                        "an orthographic camera needs extent ([width, height] in world units)",
                    ));
                };
                if !(ew.is_finite() && eh.is_finite() && ew > 0.0 && eh > 0.0) {
                    return Err(SceneError::invalid(
                        "/camera/extent",
                        "extent must be positive",
                    ));
                }
                let (a, b) = (ew / eh, w as f64 / h as f64);
                if ((a - b) / b).abs() > 1e-3 {
                    return Err(SceneError::invalid(
                        "/camera/extent",
                        format!(
                            "extent {ew}×{eh} does not have the resolution's aspect ratio {w}:{h}"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
