//! Reading a job request: JSON, then the request's shape, the settings, the
//! scene and the server's limits, each error with the JSON pointer of the
//! bad value. Runs on a blocking thread (an inline scene may be large).

use super::error::ApiError;
use super::reference::ReferenceSpec;
use super::Limits;
use crate::render::Settings;
use crate::scene::{self, SceneDesc, SceneError, SceneErrorKind};
use serde::Deserialize;
use serde_json::Value;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JobRequest {
    scene: Value,
    #[serde(default)]
    settings: Option<Value>,
    #[serde(default)]
    priority: Option<i32>,
    #[serde(default)]
    reference: Option<ReferenceSpec>,
}

/// A request that passed every check.
pub struct Valid {
    pub scene: Value,
    pub scene_name: Option<String>,
    pub settings: Settings,
    pub priority: i32,
    pub resolution: [u32; 2],
    pub reference: Option<ReferenceSpec>,
}

pub const PRIORITY_RANGE: std::ops::RangeInclusive<i32> = -1000..=1000;

fn scene_error(e: SceneError) -> ApiError {
    let code = match e.kind {
        SceneErrorKind::Invalid => "invalid_scene",
        SceneErrorKind::Unsupported => "unsupported_scene",
        SceneErrorKind::TooLarge => "limit_exceeded",
    };
    ApiError::Unprocessable {
        code,
        message: e.message,
        path: Some(e.path),
    }
}

/// Parses the scene of a request or a stored job: a bundled name or an
/// inline object. Errors carry pointers under `/scene`.
pub fn parse_scene(scene: &Value) -> Result<SceneDesc, ApiError> {
    match scene {
        Value::String(name) => {
            let Some(text) = scene::bundled(name) else {
                let names: Vec<&str> = scene::BUNDLED.iter().map(|(n, _)| *n).collect();
                return Err(ApiError::unprocessable(
                    "unknown_scene",
                    "/scene",
                    format!(
                        "no bundled scene named {name:?} (bundled: {}); see GET /v1/scenes",
                        names.join(", ")
                    ),
                ));
            };
            scene::parse_str(text).map_err(|e| scene_error(e.under("/scene")))
        }
        Value::Object(_) => scene::parse_value(scene).map_err(|e| scene_error(e.under("/scene"))),
        _ => Err(ApiError::unprocessable(
            "invalid_scene",
            "/scene",
            "expected a scene object or the name of a bundled scene",
        )),
    }
}

/// Reads a JSON body.
pub fn parse_json(body: &[u8]) -> Result<Value, ApiError> {
    serde_json::from_slice(body).map_err(|e| ApiError::BadRequest {
        code: "malformed_json",
        message: format!("the body is not valid JSON: {e}"),
    })
}

pub fn validate(body: &[u8], limits: &Limits) -> Result<Valid, ApiError> {
    validate_value(parse_json(body)?, limits)
}

/// Checks a job request already read as JSON.
pub fn validate_value(value: Value, limits: &Limits) -> Result<Valid, ApiError> {
    if !value.is_object() {
        return Err(ApiError::unprocessable(
            "invalid_request",
            "",
            "expected a JSON object with \"scene\" and optionally \"settings\", \"priority\" and \"reference\"",
        ));
    }
    let req: JobRequest = serde_path_to_error::deserialize(&value).map_err(|e| {
        ApiError::unprocessable(
            "invalid_request",
            scene::pointer_of(e.path()),
            e.inner().to_string(),
        )
    })?;
    let settings: Settings = match &req.settings {
        None | Some(Value::Null) => Settings::default(),
        Some(v) => serde_path_to_error::deserialize(v).map_err(|e| {
            ApiError::unprocessable(
                "invalid_settings",
                format!("/settings{}", scene::pointer_of(e.path())),
                e.inner().to_string(),
            )
        })?,
    };
    settings.validate().map_err(|e| {
        ApiError::unprocessable(
            "invalid_settings",
            format!("/settings/{}", e.key),
            e.message,
        )
    })?;
    let priority = req.priority.unwrap_or(0);
    if !PRIORITY_RANGE.contains(&priority) {
        return Err(ApiError::unprocessable(
            "invalid_request",
            "/priority",
            format!(
                "priority must be between {} and {}",
                PRIORITY_RANGE.start(),
                PRIORITY_RANGE.end()
            ),
        ));
    }
    let desc = parse_scene(&req.scene)?;
    let (resolution, res_path) = match settings.resolution {
        Some(r) => (r, "/settings/resolution"),
        None => (desc.camera.resolution, "/scene/camera/resolution"),
    };
    check_limits(&settings, &desc, resolution, res_path, limits)?;
    Ok(Valid {
        scene_name: req.scene.as_str().map(str::to_string),
        scene: req.scene,
        settings,
        priority,
        resolution,
        reference: req.reference,
    })
}

fn check_limits(
    settings: &Settings,
    desc: &SceneDesc,
    [w, h]: [u32; 2],
    res_path: &str,
    limits: &Limits,
) -> Result<(), ApiError> {
    let over =
        |path: &str, message: String| Err(ApiError::unprocessable("limit_exceeded", path, message));
    if w > limits.max_dimension || h > limits.max_dimension {
        return over(
            res_path,
            format!(
                "resolution [{w}, {h}] is over this server's limit of {} pixels a side",
                limits.max_dimension
            ),
        );
    }
    if w as u64 * h as u64 > limits.max_pixels {
        return over(
            res_path,
            format!(
                "resolution [{w}, {h}] is over this server's limit of {} pixels",
                limits.max_pixels
            ),
        );
    }
    if let Some(spp) = settings.spp {
        if spp > limits.max_spp {
            return over(
                "/settings/spp",
                format!(
                    "spp {spp} is over this server's limit of {}",
                    limits.max_spp
                ),
            );
        }
    }
    if let Some(t) = settings.time_limit_s {
        if t > limits.max_time_limit_s {
            return over(
                "/settings/time_limit_s",
                format!(
                    "time_limit_s {t} is over this server's limit of {} s",
                    limits.max_time_limit_s
                ),
            );
        }
    }
    // The count the scene builder checks, done here so the client hears of
    // it at once rather than as a failed job.
    let triangles = crate::scene::triangle_count(desc);
    if triangles > limits.max_triangles {
        return over(
            "/scene/shapes",
            format!(
                "the scene has {triangles} triangles, over this server's limit of {}",
                limits.max_triangles
            ),
        );
    }
    Ok(())
}
