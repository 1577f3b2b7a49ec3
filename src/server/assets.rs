//! Uploaded assets: the files `gltf` shapes name (a .glb, or a .gltf with
//! its .bin and images), kept under the data folder's `assets/` and found
//! there by the relative path a scene gives.
//!
//! - `PUT /v1/assets/{path}`: the body is the file, stored at `path`
//!   (`models/duck.glb`); 201 when new, 200 when it replaced a file.
//! - `GET /v1/assets`: every stored file with its size.
//!
//! A path is checked as a scene's is (no `..`, no absolute path, no URI
//! scheme; see [`crate::scene::assets`]); a body over the limit is a 413.
//! The file is written beside the folder and renamed into place, so a job
//! never reads half an upload.

use super::error::ApiError;
use super::AppState;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, put};
use axum::{Json, Router};
use serde_json::json;

pub fn router(max_bytes: usize) -> Router<AppState> {
    Router::new().route("/v1/assets", get(list)).route(
        "/v1/assets/{*path}",
        put(upload).layer(DefaultBodyLimit::max(max_bytes)),
    )
}

async fn upload(
    State(state): State<AppState>,
    Path(path): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let max = state.config.limits.max_asset_bytes;
    let body = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge {
                message: format!(
                    "the file is over this server's limit of {max} bytes for an asset"
                ),
            }
        } else {
            ApiError::BadRequest {
                code: "invalid_body",
                message: e.body_text(),
            }
        }
    })?;
    let parts = crate::scene::assets::check_relative(&path)
        .map_err(|e| ApiError::unprocessable("invalid_asset_path", "", e.0))?;
    let parts: Vec<String> = parts.into_iter().map(str::to_string).collect();
    let root = state.config.asset_dir();
    let staging = state.config.data_dir.join("assets-upload");
    let replaced = tokio::task::spawn_blocking(move || -> Result<bool, ApiError> {
        let mut dest = root.clone();
        dest.extend(&parts);
        // A folder on the way that is a file (or the reverse) is the
        // client's conflict, not our fault.
        let mut dir = root.clone();
        for p in &parts[..parts.len() - 1] {
            dir.push(p);
            if dir.exists() && !dir.is_dir() {
                return Err(ApiError::Conflict {
                    code: "asset_conflict",
                    message: format!("{} is a file, not a folder", rel(&root, &dir)),
                });
            }
        }
        if dest.is_dir() {
            return Err(ApiError::Conflict {
                code: "asset_conflict",
                message: format!("{} is a folder", rel(&root, &dest)),
            });
        }
        std::fs::create_dir_all(dest.parent().unwrap_or(&root))?;
        std::fs::create_dir_all(&staging)?;
        let tmp = staging.join(uuid::Uuid::new_v4().to_string());
        std::fs::write(&tmp, &body)?;
        let replaced = dest.exists();
        std::fs::rename(&tmp, &dest)?;
        Ok(replaced)
    })
    .await??;
    let status = if replaced {
        StatusCode::OK
    } else {
        StatusCode::CREATED
    };
    let size = state_len(&state, &path).await;
    tracing::info!(path, bytes = size, "asset stored");
    Ok((status, Json(json!({"path": path, "bytes": size}))).into_response())
}

async fn state_len(state: &AppState, path: &str) -> u64 {
    let p = state.config.asset_dir().join(path);
    tokio::fs::metadata(p).await.map_or(0, |m| m.len())
}

fn rel(root: &std::path::Path, p: &std::path::Path) -> String {
    p.strip_prefix(root)
        .unwrap_or(p)
        .to_string_lossy()
        .replace('\\', "/")
}

async fn list(State(state): State<AppState>) -> Result<Json<serde_json::Value>, ApiError> {
    let root = state.config.asset_dir();
    let files = tokio::task::spawn_blocking(move || {
        let mut out = Vec::new();
        let mut stack = vec![root.clone()];
        while let Some(dir) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for e in entries.flatten() {
                let p = e.path();
                match e.file_type() {
                    Ok(t) if t.is_dir() => stack.push(p),
                    Ok(t) if t.is_file() => {
                        let bytes = e.metadata().map_or(0, |m| m.len());
                        out.push(json!({"path": rel(&root, &p), "bytes": bytes}));
                    }
                    _ => {}
                }
            }
        }
        out.sort_by(|a, b| a["path"].as_str().cmp(&b["path"].as_str()));
        out
    })
    .await?;
    Ok(Json(json!({ "assets": files })))
}
