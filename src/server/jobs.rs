//! `/v1/jobs`: submit, list, read, cancel; a job's images and its
//! convergence report. (The streams of a job are in `streams.rs`, its share
//! URLs in `share.rs`, the renders in `worker.rs`.)

use super::error::ApiError;
use super::http::{created, svg_response, ApiQuery, Format, JobId, JsonBody};
use super::model::{now_ms, rfc3339, JobView, ProgressView, Status};
use super::reference::{self, ReferenceSpec};
use super::{submit, worker, AppState};
use crate::report::Series;
use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Deserialize;
use std::sync::atomic::Ordering;
use std::time::Duration;
use uuid::Uuid;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs", get(list_jobs).post(create_job))
        .route("/v1/jobs/{id}", get(get_job).delete(cancel_job))
        .route("/v1/jobs/{id}/image.png", get(image_png))
        .route("/v1/jobs/{id}/image.exr", get(image_exr))
        .route("/v1/jobs/{id}/report", get(job_report))
        .route("/v1/jobs/{id}/report.svg", get(job_report_svg))
}

async fn create_job(State(state): State<AppState>, body: JsonBody) -> Result<Response, ApiError> {
    let r = create(&state, body.0).await;
    if r.is_err() {
        state.metrics.jobs_rejected.fetch_add(1, Ordering::Relaxed);
    }
    r
}

async fn create(state: &AppState, body: Bytes) -> Result<Response, ApiError> {
    state.refuse_if_stopping()?;
    let valid = submit::check_request(state, body).await?;
    if let Some(r) = &valid.reference {
        reference::check(state, r, valid.resolution).await?;
    }
    state.check_queue_room(1).await?;
    let job = valid.new_job(
        valid.settings.clone(),
        valid.priority,
        valid.reference.clone(),
    );
    let view = state.enqueue(job, Some(valid.loaded.clone())).await?;
    Ok(created(&format!("/v1/jobs/{}", view.id), Json(view)))
}

async fn get_job(
    State(state): State<AppState>,
    JobId(id): JobId,
) -> Result<Json<JobView>, ApiError> {
    Ok(Json(state.view(id).await?))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ListQuery {
    status: Option<String>,
    limit: Option<u32>,
    offset: Option<u64>,
}

#[derive(serde::Serialize)]
struct JobList {
    jobs: Vec<JobView>,
    total: u64,
    limit: u32,
    offset: u64,
    next_offset: Option<u64>,
}

const MAX_PAGE: u32 = 500;
/// The largest `offset` (SQLite's integers are signed 64-bit).
pub const MAX_OFFSET: u64 = i64::MAX as u64;

async fn list_jobs(
    State(state): State<AppState>,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> Result<Json<JobList>, ApiError> {
    let bad = |message: String| ApiError::BadRequest {
        code: "invalid_query",
        message,
    };
    let status = match q.status.as_deref() {
        None | Some("") => None,
        Some(s) => Some(Status::parse(s).ok_or_else(|| {
            bad(format!(
                "unknown status {s:?}: expected one of queued, running, completed, failed, canceled"
            ))
        })?),
    };
    let limit = q.limit.unwrap_or(50);
    if limit == 0 || limit > MAX_PAGE {
        return Err(bad(format!("limit must be between 1 and {MAX_PAGE}")));
    }
    let offset = q.offset.unwrap_or(0);
    if offset > MAX_OFFSET {
        return Err(bad(format!("offset must be at most {MAX_OFFSET}")));
    }
    let (mut jobs, total) = state.store.list(status, limit, offset).await?;
    // Unfinished jobs' state is fresher in memory than in the store.
    for j in &mut jobs {
        if let Some(live) = state.live(j.id) {
            *j = live.state.borrow().clone();
        }
    }
    let next = offset + jobs.len() as u64;
    Ok(Json(JobList {
        jobs,
        total,
        limit,
        offset,
        next_offset: (next < total).then_some(next),
    }))
}

/// `DELETE /v1/jobs/{id}`. One rule: the answer is 200 with the job when
/// it is canceled afterwards (it was queued or running, or was already
/// canceled: asking again changes nothing), 409 `not_cancelable` when it
/// had ended otherwise (completed or failed, also when it finished before
/// the cancel reached it), and 202 with the job while a running render is
/// still stopping.
async fn cancel_job(State(state): State<AppState>, JobId(id): JobId) -> Result<Response, ApiError> {
    if let Some(live) = state.live(id) {
        live.cancel.store(true, Ordering::Relaxed);
        if state.store.cancel_queued(id, now_ms()).await? {
            live.state.send_modify(|v| {
                v.status = Status::Canceled;
                v.finished_at = Some(rfc3339(now_ms()));
                v.progress = ProgressView::queued(&v.settings);
            });
            state.remove_live(id);
            tracing::info!(%id, "queued job canceled");
        } else {
            // Running: the render stops at its next tile (in a farm, every
            // worker's within a second); wait for the last frame to be
            // saved and the end recorded.
            state.store.request_cancel(id).await?;
            let mut rx = live.state.subscribe();
            drop(live);
            let _ = tokio::time::timeout(
                Duration::from_secs(30),
                rx.wait_for(|v| v.status.is_terminal()),
            )
            .await;
        }
    }
    let v = state.view(id).await?;
    match v.status {
        Status::Canceled => Ok(Json(v).into_response()),
        Status::Queued | Status::Running => Ok((StatusCode::ACCEPTED, Json(v)).into_response()),
        s => Err(ApiError::Conflict {
            code: "not_cancelable",
            message: format!(
                "job {id} is {}: it ended before it could be canceled; only queued and running jobs can be",
                s.as_str()
            ),
        }),
    }
}

async fn image_png(state: State<AppState>, id: JobId) -> Result<Response, ApiError> {
    image(state, id, Format::Png).await
}

async fn image_exr(state: State<AppState>, id: JobId) -> Result<Response, ApiError> {
    image(state, id, Format::Exr).await
}

async fn image(
    State(state): State<AppState>,
    JobId(id): JobId,
    format: Format,
) -> Result<Response, ApiError> {
    let (bytes, meta) = state.latest_image(id, format).await?;
    state.metrics.frames_served.fetch_add(1, Ordering::Relaxed);
    let mut resp = Response::new(Body::from(bytes));
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(format.content_type()),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{id}.{}\"", format.ext())) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    if let Some((seq, spp)) = meta {
        h.insert("x-frame-seq", HeaderValue::from(seq));
        h.insert("x-frame-spp", HeaderValue::from(spp));
    }
    Ok(resp)
}

/// A job's convergence report: its series with the job's state.
#[derive(serde::Serialize)]
struct JobReport {
    job: Uuid,
    status: Status,
    reference: Option<ReferenceSpec>,
    #[serde(flatten)]
    series: Series,
}

async fn job_report(
    State(state): State<AppState>,
    JobId(id): JobId,
) -> Result<Json<serde_json::Value>, ApiError> {
    let v = state.view(id).await?;
    let series = state.series_of(&v).await?;
    let report = JobReport {
        job: v.id,
        status: v.status,
        reference: v.reference,
        series,
    };
    Ok(Json(
        serde_json::to_value(report).map_err(anyhow::Error::from)?,
    ))
}

async fn job_report_svg(
    State(state): State<AppState>,
    JobId(id): JobId,
) -> Result<Response, ApiError> {
    let v = state.view(id).await?;
    let series = state.series_of(&v).await?;
    let title = format!(
        "{}: {} against render time",
        v.scene.as_deref().unwrap_or("job"),
        if v.reference.is_some() {
            "RMSE"
        } else {
            "estimated RMSE"
        }
    );
    Ok(svg_response(crate::report::svg::plot(&[series], &title)))
}

/// Gives freed memory back to the OS after a big request (see
/// [`worker::trim_heap`]), off the async threads.
pub fn trim_later() {
    tokio::task::spawn_blocking(worker::trim_heap);
}
