//! Running the service: `/healthz`, `/metrics`, `/openapi.yaml`, and the
//! bundled scenes (`/v1/scenes`).

use super::error::ApiError;
use super::AppState;
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};

pub const OPENAPI: &str = include_str!("../../openapi.yaml");

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/scenes", get(scenes))
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .route("/openapi.yaml", get(openapi))
}

/// The bundled scenes with a summary and their JSON.
pub fn bundled_scenes() -> serde_json::Value {
    let scenes: Vec<serde_json::Value> = crate::scene::BUNDLED
        .iter()
        .filter_map(|(name, text)| {
            let scene: serde_json::Value = serde_json::from_str(text).ok()?;
            let desc = crate::scene::parse_str(text).ok()?;
            Some(serde_json::json!({
                "name": name,
                "resolution": desc.resolution(),
                "shapes": desc.shapes.len(),
                "lights": desc.lights.len(),
                "scene": scene,
            }))
        })
        .collect();
    serde_json::json!({ "scenes": scenes })
}

async fn scenes(State(state): State<AppState>) -> Json<serde_json::Value> {
    Json(state.scenes.clone())
}

/// 200 while the server runs and its store takes writes; 503 while it
/// stops, or when the data folder cannot be written (read-only, full), so
/// an orchestrator sees the fault instead of jobs quietly failing.
async fn healthz(State(state): State<AppState>) -> Response {
    if state.is_stopping() {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(serde_json::json!({"status": "stopping"})),
        )
            .into_response();
    }
    if let Err(e) = state.store_writable().await {
        tracing::warn!(error = e, "health check: the store cannot be written");
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(serde_json::json!({"status": "store_unwritable", "error": e})),
        )
            .into_response();
    }
    Json(serde_json::json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")})).into_response()
}

async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let by_status = state.store.count_by_status().await?;
    let text = state.metrics.render(&by_status);
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response())
}

async fn openapi() -> Response {
    ([(header::CONTENT_TYPE, "application/yaml")], OPENAPI).into_response()
}
