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
use super::http::{body_error, PathText};
use super::AppState;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, put};
use axum::{Json, Router};
use serde_json::json;
use std::path::{Path, PathBuf};

pub fn router(max_bytes: usize) -> Router<AppState> {
    Router::new().route("/v1/assets", get(list)).route(
        "/v1/assets/{*path}",
        put(upload).layer(DefaultBodyLimit::max(max_bytes)),
    )
}

/// Longest part of an asset path, in bytes (what file systems allow).
const MAX_NAME_BYTES: usize = 255;
/// Longest asset path, in bytes.
const MAX_PATH_BYTES: usize = 1024;

fn bad_path(message: String) -> ApiError {
    ApiError::unprocessable("invalid_asset_path", "", message)
}

/// The parts of an asset path, checked without touching the disk.
fn checked_parts(path: &str) -> Result<Vec<String>, ApiError> {
    let parts = crate::scene::assets::check_relative(path).map_err(|e| bad_path(e.0))?;
    if path.len() > MAX_PATH_BYTES {
        return Err(bad_path(format!(
            "the path is {} bytes long, over the limit of {MAX_PATH_BYTES}",
            path.len()
        )));
    }
    if let Some(p) = parts.iter().find(|p| p.len() > MAX_NAME_BYTES) {
        return Err(bad_path(format!(
            "the part {:?}… of the path is {} bytes long, over the limit of {MAX_NAME_BYTES}",
            p.chars().take(16).collect::<String>(),
            p.len()
        )));
    }
    Ok(parts.into_iter().map(str::to_string).collect())
}

/// Checks the folders on the way to `dest` as they are on disk: a file
/// where a folder should be is a conflict, and a link is refused (reads
/// refuse links that lead out of the folder, so writes must not follow
/// one either).
fn check_folders(root: &Path, parts: &[String]) -> Result<PathBuf, ApiError> {
    let mut dir = root.to_path_buf();
    for p in &parts[..parts.len() - 1] {
        dir.push(p);
        match std::fs::symlink_metadata(&dir) {
            Ok(m) if m.file_type().is_symlink() => {
                return Err(bad_path(format!(
                    "{} is a link: uploads are not written through links",
                    rel(root, &dir)
                )))
            }
            // A folder on the way that is a file is the client's conflict.
            Ok(m) if !m.is_dir() => {
                return Err(ApiError::Conflict {
                    code: "asset_conflict",
                    message: format!("{} is a file, not a folder", rel(root, &dir)),
                })
            }
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => break,
            Err(e) => return Err(e.into()),
        }
    }
    let dest = parts.iter().fold(root.to_path_buf(), |d, p| d.join(p));
    match std::fs::symlink_metadata(&dest) {
        Ok(m) if m.is_dir() => Err(ApiError::Conflict {
            code: "asset_conflict",
            message: format!("{} is a folder", rel(root, &dest)),
        }),
        _ => Ok(dest),
    }
}

/// An I/O error of an upload: a name the file system refuses is the
/// client's 422; the rest is ours (503 for a full or read-only disk).
fn upload_error(e: std::io::Error) -> ApiError {
    if e.kind() == std::io::ErrorKind::InvalidFilename {
        bad_path(format!("the file system refuses this name: {e}"))
    } else {
        e.into()
    }
}

async fn upload(
    State(state): State<AppState>,
    PathText(path): PathText,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let max = state.config.limits.max_asset_bytes;
    let body = body.map_err(|e| match body_error(max, e) {
        ApiError::PayloadTooLarge { .. } => ApiError::PayloadTooLarge {
            message: format!("the file is over this server's limit of {max} bytes for an asset"),
        },
        other => other,
    })?;
    if body.is_empty() {
        return Err(ApiError::BadRequest {
            code: "invalid_body",
            message: "the body is empty: send the file's bytes".into(),
        });
    }
    let parts = checked_parts(&path)?;
    let root = state.config.asset_dir();
    let staging = state.config.data_dir.join("assets-upload");
    let replaced = tokio::task::spawn_blocking(move || -> Result<bool, ApiError> {
        let dest = check_folders(&root, &parts)?;
        let parent = dest.parent().unwrap_or(&root).to_path_buf();
        std::fs::create_dir_all(&parent).map_err(upload_error)?;
        // Created folders are checked again: nothing may have put a link
        // there meanwhile.
        check_folders(&root, &parts)?;
        std::fs::create_dir_all(&staging)?;
        let tmp = staging.join(uuid::Uuid::new_v4().to_string());
        let staged = (|| {
            use std::io::Write;
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&body)?;
            f.sync_all()
        })();
        if let Err(e) = staged {
            let _ = std::fs::remove_file(&tmp);
            return Err(e.into());
        }
        let replaced = dest.exists();
        if let Err(e) = std::fs::rename(&tmp, &dest) {
            let _ = std::fs::remove_file(&tmp);
            return Err(upload_error(e));
        }
        if let Ok(d) = std::fs::File::open(&parent) {
            let _ = d.sync_all();
        }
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

fn rel(root: &Path, p: &Path) -> String {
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
