//! Share URLs: `POST /v1/jobs/{id}/share` and `POST /v1/events/share` mint
//! read-only, expiring tokens (see `auth.rs` for what they open) and the
//! URLs that carry them.

use super::auth::{unix_now, Resource, DEFAULT_TTL_S, MAX_TTL_S};
use super::error::ApiError;
use super::http::{integer_u64, JobId, MaybeJson};
use super::model::rfc3339;
use super::AppState;
use axum::extract::State;
use axum::routing::post;
use axum::{Json, Router};
use serde::Deserialize;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs/{id}/share", post(share_job))
        .route("/v1/events/share", post(share_events))
}

/// The optional body: how long the token lives (null or absent: 1 h).
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ShareRequest {
    #[serde(default, deserialize_with = "integer_u64")]
    ttl_s: Option<u64>,
}

fn ttl_of(body: Option<ShareRequest>) -> Result<u64, ApiError> {
    let ttl = body.unwrap_or_default().ttl_s.unwrap_or(DEFAULT_TTL_S);
    if ttl == 0 || ttl > MAX_TTL_S {
        return Err(ApiError::unprocessable(
            "invalid_request",
            "/ttl_s",
            format!("ttl_s must be between 1 and {MAX_TTL_S} seconds"),
        ));
    }
    Ok(ttl)
}

fn expiry(ttl: u64) -> (u64, String) {
    let exp = unix_now().saturating_add(ttl);
    (
        exp,
        rfc3339(i64::try_from(exp).unwrap_or(i64::MAX / 1000) * 1000),
    )
}

/// `POST /v1/jobs/{id}/share`: read-only URLs of one job.
async fn share_job(
    State(state): State<AppState>,
    JobId(id): JobId,
    MaybeJson(body): MaybeJson<ShareRequest>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let ttl = ttl_of(body)?;
    // Only an existing job: a share URL of nothing would only confuse.
    state.view(id).await?;
    let (exp, at) = expiry(ttl);
    let token = state.share_token(Resource::Job(id), exp);
    let url = |p: &str| format!("/v1/jobs/{id}{p}?token={token}");
    Ok(Json(serde_json::json!({
        "token": token,
        "scope": "read",
        "expires_at": at,
        "expires_in_s": ttl,
        "urls": {
            "job": url(""),
            "image_png": url("/image.png"),
            "image_exr": url("/image.exr"),
            "frames": url("/frames"),
            "events": url("/events"),
            "report": url("/report"),
            "report_svg": url("/report.svg"),
        }
    })))
}

/// `POST /v1/events/share`: a read-only URL of the stream of every job.
async fn share_events(
    State(state): State<AppState>,
    MaybeJson(body): MaybeJson<ShareRequest>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let ttl = ttl_of(body)?;
    let (exp, at) = expiry(ttl);
    let token = state.share_token(Resource::Events, exp);
    Ok(Json(serde_json::json!({
        "token": token,
        "scope": "read",
        "expires_at": at,
        "expires_in_s": ttl,
        "url": format!("/v1/events?token={token}"),
    })))
}
