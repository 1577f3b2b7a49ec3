//! Reading a job request: JSON, then the request's shape, the settings, the
//! scene and the server's limits, each error with the JSON pointer of the
//! bad value. The scene is parsed and its files imported here, once: the
//! [`Valid`] request carries the loaded scene to the queue and the worker.
//! Runs on a blocking thread, within the parse budget (an inline scene may
//! be large).

use super::error::ApiError;
use super::http::parse_json;
use super::reference::ReferenceSpec;
use super::store::NewJob;
use super::{AppState, Limits};
use crate::render::Settings;
use crate::scene::{self, BuildLimits, Loaded, SceneError, SceneErrorKind, SceneSource};
use axum::body::Bytes;
use serde::Deserialize;
use serde_json::value::RawValue;
use serde_json::Value;
use std::sync::Arc;
use uuid::Uuid;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JobRequest<'a> {
    #[serde(borrow)]
    scene: &'a RawValue,
    #[serde(default)]
    settings: Option<Value>,
    #[serde(default)]
    priority: Option<i32>,
    #[serde(default)]
    reference: Option<ReferenceSpec>,
}

/// A request that passed every check, with its scene loaded.
pub struct Valid {
    pub source: SceneSource,
    /// Shared by every job of the request (a comparison has several).
    pub loaded: Arc<Loaded>,
    pub settings: Settings,
    pub priority: i32,
    pub resolution: [u32; 2],
    pub reference: Option<ReferenceSpec>,
}

impl Valid {
    /// A job of this request's scene with these settings.
    pub fn new_job(
        &self,
        settings: Settings,
        priority: i32,
        reference: Option<ReferenceSpec>,
    ) -> NewJob {
        NewJob {
            id: Uuid::new_v4(),
            priority,
            scene: self.source.to_json(),
            scene_name: self.source.bundled_name().map(str::to_string),
            settings,
            resolution: self.resolution,
            created_at: super::model::now_ms(),
            reference,
        }
    }
}

pub const PRIORITY_RANGE: std::ops::RangeInclusive<i32> = -1000..=1000;

/// A scene error as the API's, under `/scene`.
pub fn scene_error(e: SceneError) -> ApiError {
    let e = e.under("/scene");
    let code = match e.kind {
        SceneErrorKind::Invalid => "invalid_scene",
        SceneErrorKind::Unsupported => "unsupported_scene",
        SceneErrorKind::TooLarge => "limit_exceeded",
        SceneErrorKind::Unknown => "unknown_scene",
    };
    ApiError::Unprocessable {
        code,
        message: e.message,
        path: Some(e.path),
    }
}

/// Runs `f` on the body on a blocking thread, once the parse budget has
/// room for it; afterwards the memory the parse freed goes back to the OS.
pub async fn parse_blocking<R: Send + 'static>(
    state: &AppState,
    body: Bytes,
    f: impl FnOnce(&[u8], &Limits, &BuildLimits) -> Result<R, ApiError> + Send + 'static,
) -> Result<R, ApiError> {
    let permit = state.parse_permit(body.len()).await?;
    let limits = state.config.limits.clone();
    let build = state.config.build_limits();
    let big = body.len() > 1 << 20;
    let r = tokio::task::spawn_blocking(move || {
        let r = f(&body, &limits, &build);
        drop(body);
        r
    })
    .await?;
    drop(permit);
    if big {
        super::jobs::trim_later();
    }
    r
}

/// Reads and checks a job request.
pub async fn check_request(state: &AppState, body: Bytes) -> Result<Valid, ApiError> {
    let farm = state.store.is_farm();
    parse_blocking(state, body, move |body, limits, build| {
        let req: JobRequest = parse_json(body)?;
        let valid = check(
            req.scene,
            req.settings.as_ref(),
            req.priority,
            req.reference,
            limits,
            build,
        )?;
        // A farm's batches are fixed ranges of sample indices, merged as
        // they come: nothing there stops on an error or allocates by it yet.
        if farm && valid.settings.target_error.is_some() {
            return Err(ApiError::unprocessable(
                "invalid_settings",
                "/settings/target_error",
                "target_error and adaptive are not supported by a render farm (--database postgres://…) yet: give spp or time_limit_s".to_string(),
            ));
        }
        Ok(valid)
    })
    .await
}

/// Checks the parts of a job request (also a comparison's): the settings,
/// the priority, the scene (parsed and its files imported) and the limits.
pub fn check(
    scene: &RawValue,
    settings: Option<&Value>,
    priority: Option<i32>,
    reference: Option<ReferenceSpec>,
    limits: &Limits,
    build: &BuildLimits,
) -> Result<Valid, ApiError> {
    let settings: Settings = match settings {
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
    let priority = priority.unwrap_or(0);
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
    let source = SceneSource::from_json(scene.get()).map_err(scene_error)?;
    // Parsed and imported once: a missing or refused file, an unsupported
    // extension or too many triangles is the client's 4xx now, not a
    // failed job later.
    let loaded = source.load(build).map_err(scene_error)?;
    let (resolution, res_path) = match settings.resolution {
        Some(r) => (r, "/settings/resolution"),
        None => (loaded.desc.resolution(), "/scene/camera/resolution"),
    };
    check_limits(&settings, resolution, res_path, limits)?;
    Ok(Valid {
        source,
        loaded: Arc::new(loaded),
        settings,
        priority,
        resolution,
        reference,
    })
}

fn check_limits(
    settings: &Settings,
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
    Ok(())
}
