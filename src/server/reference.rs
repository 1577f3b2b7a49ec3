//! References: the images a job's true error is measured against. A job
//! names one of three kinds; the image is loaded when the job starts.
//!
//! - `{"bundled": "cornell-box"}`: a reference shipped in the binary
//!   ([`crate::scene::REFERENCES`]);
//! - `{"upload": "<id>"}`: a linear EXR uploaded with `POST /v1/references`,
//!   kept under the data dir's `references/`;
//! - `{"job": "<id>"}`: another job's final image. The job waits in the
//!   queue until that one ends, and fails if it did not complete.

use super::error::ApiError;
use super::http::{body_error, created, PathText};
use super::model::Status;
use super::store::Store;
use super::AppState;
use crate::render::Image;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::State;
use axum::http::{header, HeaderMap};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use uuid::Uuid;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/references", get(list).post(upload))
        .route("/v1/references/{id}", get(get_one))
}

/// What a job's `reference` names.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// Another job's final image.
    Job(Uuid),
    /// A reference bundled with a scene (`GET /v1/references`).
    Bundled(String),
    /// An EXR uploaded with `POST /v1/references`.
    Upload(Uuid),
}

impl ReferenceSpec {
    /// The job this one must wait for, if any.
    pub fn depends_on(&self) -> Option<Uuid> {
        match self {
            ReferenceSpec::Job(id) => Some(*id),
            _ => None,
        }
    }
}

/// Where an uploaded reference lives in the store.
pub fn upload_key(id: Uuid) -> String {
    format!("references/{id}.exr")
}

/// Checks at submission that the reference exists and has the render's
/// size; errors point at `/reference`.
pub async fn check(
    state: &AppState,
    spec: &ReferenceSpec,
    resolution: [u32; 2],
) -> Result<(), ApiError> {
    let bad =
        |code: &'static str, message: String| ApiError::unprocessable(code, "/reference", message);
    let size = match spec {
        ReferenceSpec::Bundled(name) => match crate::scene::bundled_reference(name) {
            Some(r) => r.resolution,
            None => {
                let names: Vec<&str> = crate::scene::REFERENCES.iter().map(|r| r.name).collect();
                return Err(bad(
                    "unknown_reference",
                    format!(
                        "no bundled reference named {name:?} (bundled: {}); see GET /v1/references",
                        names.join(", ")
                    ),
                ));
            }
        },
        ReferenceSpec::Upload(id) => {
            let Some(bytes) = state.store.get_file(&upload_key(*id)).await? else {
                return Err(bad(
                    "unknown_reference",
                    format!(
                        "no uploaded reference with id {id}; upload one with POST /v1/references"
                    ),
                ));
            };
            let img = tokio::task::spawn_blocking(move || crate::image::decode_exr(&bytes))
                .await?
                .map_err(|e| ApiError::Internal(anyhow::anyhow!("stored reference {id}: {e}")))?;
            [img.width, img.height]
        }
        ReferenceSpec::Job(id) => match state.view(*id).await {
            Ok(v) => {
                if matches!(v.status, Status::Failed | Status::Canceled) {
                    return Err(bad(
                        "reference_unavailable",
                        format!(
                            "job {id} is {} and will have no final image to compare against",
                            v.status.as_str()
                        ),
                    ));
                }
                v.resolution
            }
            Err(ApiError::NotFound { .. }) => {
                return Err(bad("unknown_reference", format!("no job with id {id}")))
            }
            Err(e) => return Err(e),
        },
    };
    if size != resolution {
        return Err(bad(
            "reference_mismatch",
            format!(
                "the reference is {}×{} but the render is {}×{}",
                size[0], size[1], resolution[0], resolution[1]
            ),
        ));
    }
    Ok(())
}

/// Why a job has no reference image.
#[derive(Debug)]
pub enum LoadError {
    /// It is not there, or not an image: the job cannot have it.
    Unavailable(String),
    /// The store did not answer (a database away): it may be there later.
    Store(String),
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoadError::Unavailable(m) | LoadError::Store(m) => f.write_str(m),
        }
    }
}

/// Loads the image when the job starts. `job_status` tells the state of a
/// referenced job; the error says why there is no image.
pub async fn load(
    store: &Store,
    spec: &ReferenceSpec,
    job_status: Option<Status>,
) -> Result<Image, LoadError> {
    use LoadError::{Store as Away, Unavailable};
    let (bytes, what): (Vec<u8>, String) = match spec {
        ReferenceSpec::Bundled(name) => {
            let r = crate::scene::bundled_reference(name)
                .ok_or_else(|| Unavailable(format!("no bundled reference named {name:?}")))?;
            (r.exr.to_vec(), format!("bundled reference {name}"))
        }
        ReferenceSpec::Upload(id) => {
            let what = format!("uploaded reference {id}");
            match store.get_file(&upload_key(*id)).await {
                Ok(Some(b)) => (b, what),
                Ok(None) => return Err(Unavailable(format!("{what}: it is not in the store"))),
                Err(e) => return Err(Away(format!("{what}: {e:#}"))),
            }
        }
        ReferenceSpec::Job(id) => {
            if job_status != Some(Status::Completed) {
                return Err(Unavailable(format!(
                    "the reference job {id} did not complete (it is {})",
                    job_status.map_or("gone", Status::as_str)
                )));
            }
            let what = format!("the image of reference job {id}");
            match store.get_file(&format!("jobs/{id}/image.exr")).await {
                Ok(Some(b)) => (b, what),
                Ok(None) => return Err(Unavailable(format!("{what}: it is not in the store"))),
                Err(e) => return Err(Away(format!("{what}: {e:#}"))),
            }
        }
    };
    tokio::task::spawn_blocking(move || {
        crate::image::decode_exr(&bytes).map_err(|e| Unavailable(format!("{what}: {e}")))
    })
    .await
    .map_err(|e| Unavailable(e.to_string()))?
}

/// The bundled references, for `GET /v1/references`.
pub fn bundled_list() -> serde_json::Value {
    let list: Vec<serde_json::Value> = crate::scene::REFERENCES
        .iter()
        .map(|r| {
            serde_json::json!({
                "name": r.name,
                "resolution": r.resolution,
                "max_depth": r.max_depth,
                "about": r.about,
            })
        })
        .collect();
    serde_json::json!({ "bundled": list })
}

async fn list() -> Json<serde_json::Value> {
    Json(bundled_list())
}

async fn upload(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = body.map_err(|e| body_error(state.config.limits.max_body_bytes, e))?;
    if let Some(ct) = headers.get(header::CONTENT_TYPE) {
        let ct = ct.to_str().unwrap_or("");
        let mime = ct.split(';').next().unwrap_or("").trim();
        if !["image/x-exr", "image/aces", "application/octet-stream"].contains(&mime) {
            return Err(ApiError::UnsupportedMediaType {
                message: format!(
                    "a reference must be an OpenEXR file (image/x-exr or application/octet-stream), not {ct:?}"
                ),
            });
        }
    }
    let id = Uuid::new_v4();
    let checked = body.clone();
    let (w, h) = tokio::task::spawn_blocking(move || -> Result<(u32, u32), ApiError> {
        let body = checked;
        let img = crate::image::decode_exr(&body).map_err(|e| {
            ApiError::unprocessable(
                "invalid_reference",
                "",
                format!("the body is not a readable linear RGB OpenEXR image: {e}"),
            )
        })?;
        if img.data.iter().flatten().any(|v| !v.is_finite()) {
            return Err(ApiError::unprocessable(
                "invalid_reference",
                "",
                "the image has NaN or infinite pixels",
            ));
        }
        Ok((img.width, img.height))
    })
    .await??;
    state.store.put_file(&upload_key(id), body.to_vec()).await?;
    tracing::info!(%id, width = w, height = h, "reference uploaded");
    let loc = format!("/v1/references/{id}");
    Ok(created(
        &loc,
        Json(serde_json::json!({
            "id": id,
            "resolution": [w, h],
            "use_as": {"upload": id},
            "links": {"self": loc},
        })),
    ))
}

async fn get_one(
    State(state): State<AppState>,
    PathText(id): PathText,
) -> Result<Response, ApiError> {
    let not_found = || ApiError::NotFound {
        code: "reference_not_found",
        message: format!("no uploaded reference with id {id:?}"),
    };
    let uuid: Uuid = id.parse().map_err(|_| not_found())?;
    match state.store.get_file(&upload_key(uuid)).await? {
        Some(b) => Ok(([(header::CONTENT_TYPE, "image/x-exr")], b).into_response()),
        None => Err(not_found()),
    }
}
