//! Routes and handlers. Every error is an [`ApiError`] in the contract's
//! JSON shape, including unknown routes and wrong methods.

use super::error::ApiError;
use super::jobs::{exr_of, Live};
use super::model::{now_ms, JobView, ProgressView, Status};
use super::reference::{self, ReferenceSpec};
use super::store::NewJob;
use super::{auth, comparisons, dashboard, hub, streams, submit, AppState};
use crate::report::Series;
use axum::body::{Body, Bytes};
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use std::sync::atomic::Ordering;
use std::time::Duration;
use uuid::Uuid;

/// Every route, as (method, path in OpenAPI's template syntax). The router
/// is built from the same paths and a test checks `openapi.yaml` against
/// this list.
pub const ROUTES: &[(&str, &str)] = &[
    ("POST", "/v1/jobs"),
    ("GET", "/v1/jobs"),
    ("GET", "/v1/jobs/{id}"),
    ("DELETE", "/v1/jobs/{id}"),
    ("GET", "/v1/jobs/{id}/image.png"),
    ("GET", "/v1/jobs/{id}/image.exr"),
    ("GET", "/v1/jobs/{id}/frames"),
    ("GET", "/v1/jobs/{id}/events"),
    ("GET", "/v1/jobs/{id}/report"),
    ("GET", "/v1/jobs/{id}/report.svg"),
    ("GET", "/v1/references"),
    ("POST", "/v1/references"),
    ("GET", "/v1/references/{id}"),
    ("POST", "/v1/comparisons"),
    ("GET", "/v1/comparisons/{id}"),
    ("GET", "/v1/comparisons/{id}/report.svg"),
    ("GET", "/v1/scenes"),
    ("GET", "/v1/assets"),
    ("PUT", "/v1/assets/{path}"),
    ("GET", "/healthz"),
    ("GET", "/metrics"),
    ("GET", "/openapi.yaml"),
    // Embedding: the dashboard, one stream of every job, share URLs.
    ("GET", "/"),
    ("GET", "/dashboard.js"),
    ("GET", "/dashboard.css"),
    ("GET", "/v1/events"),
    ("POST", "/v1/events/share"),
    ("POST", "/v1/jobs/{id}/share"),
];

pub const OPENAPI: &str = include_str!("../../openapi.yaml");

/// The whole API over `state`.
pub fn app(state: AppState) -> Router {
    let body_limit = state.config.limits.max_body_bytes;
    Router::new()
        .route("/v1/jobs", get(list_jobs).post(create_job))
        .route("/v1/jobs/{id}", get(get_job).delete(cancel_job))
        .route("/v1/jobs/{id}/image.png", get(image_png))
        .route("/v1/jobs/{id}/image.exr", get(image_exr))
        .route("/v1/jobs/{id}/frames", get(streams::frames))
        .route("/v1/jobs/{id}/events", get(streams::events))
        .route("/v1/jobs/{id}/report", get(job_report))
        .route("/v1/jobs/{id}/report.svg", get(job_report_svg))
        .route(
            "/v1/references",
            get(list_references).post(upload_reference),
        )
        .route("/v1/references/{id}", get(get_reference))
        .route("/v1/comparisons", post(comparisons::create))
        .route("/v1/comparisons/{id}", get(comparisons::get))
        .route("/v1/comparisons/{id}/report.svg", get(comparisons::svg))
        .route("/v1/scenes", get(scenes))
        .merge(super::assets::router(state.config.limits.max_asset_bytes))
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .route("/openapi.yaml", get(openapi))
        .route("/v1/events", get(hub::events))
        .route("/v1/events/share", post(auth::share_events))
        .route("/v1/jobs/{id}/share", post(auth::share_job))
        .merge(dashboard::router())
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(body_limit))
        // Tokens are checked inside CORS, so 401s carry CORS headers too and
        // preflights (which carry no token) are answered first.
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::check,
        ))
        .layer(tower::util::option_layer(state.cors.layer()))
        // No compression layer: it would buffer the frame stream.
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}

async fn not_found(uri: Uri) -> ApiError {
    ApiError::NotFound {
        code: "not_found",
        message: format!("no route {}", uri.path()),
    }
}

async fn method_not_allowed(method: Method, uri: Uri) -> ApiError {
    ApiError::MethodNotAllowed {
        message: format!("{method} is not allowed on {}", uri.path()),
    }
}

/// A job id from the path; a malformed one names no job.
pub fn job_id(raw: &str) -> Result<Uuid, ApiError> {
    raw.parse().map_err(|_| ApiError::job_not_found(raw))
}

fn query_error(e: QueryRejection) -> ApiError {
    ApiError::BadRequest {
        code: "invalid_query",
        message: e.body_text(),
    }
}

async fn create_job(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let r = create(&state, &headers, body).await;
    if r.is_err() {
        state.metrics.jobs_rejected.fetch_add(1, Ordering::Relaxed);
    }
    r
}

async fn create(
    state: &AppState,
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    if state.is_stopping() {
        return Err(ApiError::Unavailable {
            message: "the server is shutting down".into(),
        });
    }
    let body = body.map_err(|e| body_error(state, e))?;
    require_json(headers)?;
    let limits = state.config.limits.clone();
    let build = state.config.build_limits();
    let valid =
        tokio::task::spawn_blocking(move || submit::validate(&body, &limits, &build)).await??;
    if let Some(r) = &valid.reference {
        reference::check(state, r, valid.resolution).await?;
    }
    check_queue_room(state, 1).await?;
    let view = enqueue(
        state,
        NewJob {
            id: Uuid::new_v4(),
            priority: valid.priority,
            scene: valid.scene,
            scene_name: valid.scene_name,
            settings: valid.settings,
            resolution: valid.resolution,
            created_at: now_ms(),
            reference: valid.reference,
        },
    )
    .await?;
    Ok(created(&format!("/v1/jobs/{}", view.id), Json(view)))
}

/// 415 unless the body is declared JSON (or not declared at all).
pub fn require_json(headers: &HeaderMap) -> Result<(), ApiError> {
    if let Some(ct) = headers.get(header::CONTENT_TYPE) {
        let ct = ct.to_str().unwrap_or("");
        let mime = ct
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        if mime != "application/json" && !mime.ends_with("+json") {
            return Err(ApiError::UnsupportedMediaType {
                message: format!("the body must be application/json, not {ct:?}"),
            });
        }
    }
    Ok(())
}

/// 201 with a `Location`.
pub fn created(location: &str, body: impl IntoResponse) -> Response {
    let mut resp = (StatusCode::CREATED, body).into_response();
    if let Ok(loc) = HeaderValue::from_str(location) {
        resp.headers_mut().insert(header::LOCATION, loc);
    }
    resp
}

/// 429 unless `n` more jobs fit in the queue.
pub async fn check_queue_room(state: &AppState, n: usize) -> Result<(), ApiError> {
    if state.is_stopping() {
        return Err(ApiError::Unavailable {
            message: "the server is shutting down".into(),
        });
    }
    let queued = state.store.count_queued().await? as usize;
    let max = state.config.limits.max_queue;
    if queued + n > max {
        return Err(ApiError::QueueFull {
            message: if n == 1 {
                format!(
                    "the queue is full ({queued} jobs waiting, the limit is {max}); try again later"
                )
            } else {
                format!(
                    "{n} more jobs do not fit in the queue ({queued} jobs waiting, the limit is {max}); try again later"
                )
            },
        });
    }
    Ok(())
}

/// Stores a checked job, queues it and wakes a worker.
pub async fn enqueue(state: &AppState, job: NewJob) -> Result<JobView, ApiError> {
    let id = job.id;
    state.store.insert(&job).await?;
    let view = state
        .store
        .get(id)
        .await?
        .ok_or_else(|| anyhow::anyhow!("job {id} vanished after insert"))?;
    state.insert_live(Live::new(view.clone()));
    state.wake.notify_one();
    state.metrics.jobs_submitted.fetch_add(1, Ordering::Relaxed);
    tracing::info!(%id, priority = view.priority, "job queued");
    Ok(view)
}

/// The freshest view of a job: live if it is unfinished, else the store's.
pub async fn view(state: &AppState, id: Uuid) -> Result<JobView, ApiError> {
    if let Some(live) = state.live(id) {
        return Ok(live.state.borrow().clone());
    }
    state
        .store
        .get(id)
        .await?
        .ok_or_else(|| ApiError::job_not_found(&id.to_string()))
}

async fn get_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    Ok(Json(view(&state, job_id(&id)?).await?))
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

async fn list_jobs(
    State(state): State<AppState>,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> Result<Json<JobList>, ApiError> {
    let Query(q) = q.map_err(query_error)?;
    let status = match q.status.as_deref() {
        None | Some("") => None,
        Some(s) => Some(Status::parse(s).ok_or_else(|| ApiError::BadRequest {
            code: "invalid_query",
            message: format!(
                "unknown status {s:?}: expected one of queued, running, completed, failed, canceled"
            ),
        })?),
    };
    let limit = q.limit.unwrap_or(50);
    if limit == 0 || limit > MAX_PAGE {
        return Err(ApiError::BadRequest {
            code: "invalid_query",
            message: format!("limit must be between 1 and {MAX_PAGE}"),
        });
    }
    let offset = q.offset.unwrap_or(0);
    let (mut jobs, total) = state.store.list(status, limit, offset).await?;
    // Running jobs' progress is fresher in memory than in the store.
    for j in &mut jobs {
        if j.status == Status::Running {
            if let Some(live) = state.live(j.id) {
                let v = live.state.borrow().clone();
                if v.status == Status::Running {
                    *j = v;
                }
            }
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

async fn cancel_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobView>, ApiError> {
    let id = job_id(&id)?;
    if let Some(live) = state.live(id) {
        live.cancel.store(true, Ordering::Relaxed);
        if state.store.cancel_queued(id, now_ms()).await? {
            live.state.send_modify(|v| {
                v.status = Status::Canceled;
                v.finished_at = Some(super::model::rfc3339(now_ms()));
                v.progress = ProgressView::queued(&v.settings);
            });
            state.remove_live(id);
            tracing::info!(%id, "queued job canceled");
        } else {
            // Running: the render stops at its next tile; wait for the
            // worker to save the last frame and record the end.
            let mut rx = live.state.subscribe();
            drop(live);
            let _ = tokio::time::timeout(
                Duration::from_secs(10),
                rx.wait_for(|v| v.status.is_terminal()),
            )
            .await;
        }
        return Ok(Json(view(&state, id).await?));
    }
    let v = view(&state, id).await?;
    match v.status {
        Status::Canceled => Ok(Json(v)),
        s => Err(ApiError::Conflict {
            code: "not_cancelable",
            message: format!(
                "job {id} is {}: only queued and running jobs can be canceled",
                s.as_str()
            ),
        }),
    }
}

#[derive(Clone, Copy, PartialEq)]
pub enum Format {
    Png,
    Exr,
}

impl Format {
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Png => "image/png",
            Format::Exr => "image/x-exr",
        }
    }
    pub fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Exr => "exr",
        }
    }
}

async fn image_png(state: State<AppState>, id: Path<String>) -> Result<Response, ApiError> {
    image(state, id, Format::Png).await
}

async fn image_exr(state: State<AppState>, id: Path<String>) -> Result<Response, ApiError> {
    image(state, id, Format::Exr).await
}

/// The latest frame of a job, in memory while it runs, from its file after.
pub async fn latest_image(
    state: &AppState,
    id: Uuid,
    format: Format,
) -> Result<(Bytes, Option<(u64, u32)>), ApiError> {
    if let Some(live) = state.live(id) {
        let frame = live.frame.borrow().clone();
        if let Some(frame) = frame {
            let meta = Some((frame.seq, frame.spp));
            let bytes = match format {
                Format::Png => frame.png.clone(),
                Format::Exr => exr_of(frame).await?,
            };
            return Ok((bytes, meta));
        }
    }
    let v = view(state, id).await?;
    if v.has_image && v.status.is_terminal() {
        let path = state
            .store
            .job_dir(id)
            .join(format!("image.{}", format.ext()));
        match tokio::fs::read(&path).await {
            Ok(b) => return Ok((Bytes::from(b), None)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                tracing::error!(%id, path = %path.display(), "the image file of a finished job is missing");
            }
            Err(e) => return Err(e.into()),
        }
    }
    Err(ApiError::NotFound {
        code: "no_image",
        message: format!("job {id} has no frame yet (it is {})", v.status.as_str()),
    })
}

async fn image(
    State(state): State<AppState>,
    Path(id): Path<String>,
    format: Format,
) -> Result<Response, ApiError> {
    let id = job_id(&id)?;
    let (bytes, meta) = latest_image(&state, id, format).await?;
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

/// The bundled scenes with a summary and their JSON.
pub fn bundled_scenes() -> serde_json::Value {
    let scenes: Vec<serde_json::Value> = crate::scene::BUNDLED
        .iter()
        .filter_map(|(name, text)| {
            let scene: serde_json::Value = serde_json::from_str(text).ok()?;
            let desc = crate::scene::parse_value(&scene).ok()?;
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

async fn healthz(State(state): State<AppState>) -> Response {
    if state.is_stopping() {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(serde_json::json!({"status": "stopping"})),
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

/// A job's convergence report: its series with the job's state.
#[derive(serde::Serialize)]
struct JobReport {
    job: Uuid,
    status: Status,
    reference: Option<ReferenceSpec>,
    #[serde(flatten)]
    series: Series,
}

/// The series of a job: live while it runs, from its file after.
pub async fn series_of(state: &AppState, view: &JobView) -> Result<Series, ApiError> {
    if let Some(live) = state.live(view.id) {
        return Ok(live.series());
    }
    Ok(super::jobs::stored_series(state, view.id)
        .await?
        .unwrap_or_else(|| super::jobs::empty_series(view)))
}

async fn job_report(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let v = view(&state, job_id(&id)?).await?;
    let series = series_of(&state, &v).await?;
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

/// An SVG response that is never cached (it changes while a job runs).
pub fn svg_response(svg: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        svg,
    )
        .into_response()
}

async fn job_report_svg(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let v = view(&state, job_id(&id)?).await?;
    let series = series_of(&state, &v).await?;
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

async fn list_references() -> Json<serde_json::Value> {
    Json(reference::bundled_list())
}

async fn upload_reference(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = body.map_err(|e| body_error(&state, e))?;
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
    let path = reference::upload_path(&state.store, id);
    let (w, h) = tokio::task::spawn_blocking(move || -> Result<(u32, u32), ApiError> {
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
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, &body).map_err(anyhow::Error::from)?;
        std::fs::rename(&tmp, &path).map_err(anyhow::Error::from)?;
        Ok((img.width, img.height))
    })
    .await??;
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

async fn get_reference(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let not_found = || ApiError::NotFound {
        code: "reference_not_found",
        message: format!("no uploaded reference with id {id:?}"),
    };
    let uuid: Uuid = id.parse().map_err(|_| not_found())?;
    match tokio::fs::read(reference::upload_path(&state.store, uuid)).await {
        Ok(b) => Ok(([(header::CONTENT_TYPE, "image/x-exr")], b).into_response()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(not_found()),
        Err(e) => Err(e.into()),
    }
}

/// The error for a body that could not be read.
pub fn body_error(state: &AppState, e: BytesRejection) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge {
            message: format!(
                "the body is over this server's limit of {} bytes",
                state.config.limits.max_body_bytes
            ),
        }
    } else {
        ApiError::BadRequest {
            code: "invalid_body",
            message: e.body_text(),
        }
    }
}
