//! `/v1/comparisons`: `radiant compare` over HTTP. A comparison is a set of
//! ordinary jobs — one per strategy × sampler, all with the same scene and
//! budget and the same reference — plus, when the request names no
//! reference, a reference job (a long MIS + Sobol render) that the others
//! wait for. Its table and plot are computed from the jobs' reports, so the
//! jobs can be followed, streamed and canceled like any other.

use super::error::ApiError;
use super::model::{now_ms, rfc3339, Status};
use super::reference::{self, ReferenceSpec};
use super::routes::{self, job_id};
use super::store::NewJob;
use super::{submit, AppState};
use crate::render::{SamplerKind, Settings, Strategy};
use crate::report::comparison::{applicable, rank, reference_settings, Row};
use crate::scene::LightDesc;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use uuid::Uuid;

/// The request: a job request's scene, settings (whose `spp` and/or
/// `time_limit_s` are every combination's budget) and priority, plus what
/// to compare.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ComparisonRequest {
    scene: Value,
    #[serde(default)]
    settings: Option<Value>,
    #[serde(default)]
    priority: Option<i32>,
    /// Default: every strategy that can reach the scene's lights.
    #[serde(default)]
    strategies: Vec<Strategy>,
    /// Default: all five.
    #[serde(default)]
    samplers: Vec<SamplerKind>,
    /// Default: a reference job rendered first.
    #[serde(default)]
    reference: Option<ReferenceSpec>,
    /// Samples per pixel of the reference job.
    #[serde(default)]
    reference_spp: Option<u32>,
}

/// Samples per pixel of a reference job unless the request says.
pub const DEFAULT_REFERENCE_SPP: u32 = 4096;

/// One combination and its job.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Member {
    strategy: Strategy,
    sampler: SamplerKind,
    job: Uuid,
}

/// What is stored for a comparison.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Stored {
    scene: Option<String>,
    settings: Settings,
    reference: ReferenceSpec,
    /// The reference job, when the comparison made one.
    reference_job: Option<Uuid>,
    jobs: Vec<Member>,
    skipped: Vec<String>,
}

fn invalid(path: &str, message: impl Into<String>) -> ApiError {
    ApiError::unprocessable("invalid_request", path, message)
}

pub async fn create(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    if state.is_stopping() {
        return Err(ApiError::Unavailable {
            message: "the server is shutting down".into(),
        });
    }
    let body = body.map_err(|e| routes::body_error(&state, e))?;
    routes::require_json(&headers)?;
    let limits = state.config.limits.clone();
    let (req, valid, point_lights) = tokio::task::spawn_blocking(move || {
        let value = submit::parse_json(&body)?;
        if !value.is_object() {
            return Err(invalid("", "expected a JSON object with \"scene\""));
        }
        let req: ComparisonRequest = serde_path_to_error::deserialize(&value)
            .map_err(|e| invalid(&crate::scene::pointer_of(e.path()), e.inner().to_string()))?;
        // The scene, settings and limits are checked as for one job.
        let job = serde_json::json!({
            "scene": req.scene,
            "settings": req.settings,
            "priority": req.priority,
        });
        let valid = submit::validate_value(job, &limits)?;
        let desc = submit::parse_scene(&valid.scene)?;
        let points = desc
            .lights
            .iter()
            .filter(|l| matches!(l, LightDesc::Point(_)))
            .count();
        Ok((req, valid, points))
    })
    .await??;

    let (strategies, mut skipped) = applicable(&req.strategies, point_lights);
    if strategies.is_empty() {
        return Err(invalid("/strategies", skipped.join("; ")));
    }
    let mut samplers = if req.samplers.is_empty() {
        SamplerKind::ALL.to_vec()
    } else {
        req.samplers.clone()
    };
    if valid.settings.spp.is_none() {
        samplers.retain(|s| {
            let keep = !s.needs_sample_count();
            if !keep {
                skipped.push(format!(
                    "{}: it needs its sample count in advance and the budget is a time only (give settings.spp)",
                    s.name()
                ));
            }
            keep
        });
        if samplers.is_empty() {
            return Err(invalid("/samplers", skipped.join("; ")));
        }
    }
    let reference_spp = req.reference_spp.unwrap_or(DEFAULT_REFERENCE_SPP);
    if req.reference.is_none() {
        if reference_spp == 0 || reference_spp > state.config.limits.max_spp {
            return Err(ApiError::unprocessable(
                "limit_exceeded",
                "/reference_spp",
                format!(
                    "reference_spp must be between 1 and this server's limit of {}",
                    state.config.limits.max_spp
                ),
            ));
        }
    } else if req.reference_spp.is_some() {
        return Err(invalid(
            "/reference_spp",
            "reference_spp is for a reference the comparison renders; this one names its own reference",
        ));
    }
    if let Some(r) = &req.reference {
        reference::check(&state, r, valid.resolution).await?;
    }
    let n = strategies.len() * samplers.len() + usize::from(req.reference.is_none());
    routes::check_queue_room(&state, n).await?;

    let now = now_ms();
    let job = |settings: Settings, priority: i32, reference: Option<ReferenceSpec>| NewJob {
        id: Uuid::new_v4(),
        priority,
        scene: valid.scene.clone(),
        scene_name: valid.scene_name.clone(),
        settings,
        resolution: valid.resolution,
        created_at: now,
        reference,
    };
    let (reference, reference_job) = match req.reference {
        Some(r) => (r, None),
        None => {
            let settings = reference_settings(&valid.settings, reference_spp);
            let priority = (valid.priority + 1).min(*submit::PRIORITY_RANGE.end());
            let view = routes::enqueue(&state, job(settings, priority, None)).await?;
            (ReferenceSpec::Job(view.id), Some(view.id))
        }
    };
    let mut members = Vec::new();
    for &strategy in &strategies {
        for &sampler in &samplers {
            let settings = Settings {
                strategy,
                sampler,
                ..valid.settings.clone()
            };
            let view = routes::enqueue(
                &state,
                job(settings, valid.priority, Some(reference.clone())),
            )
            .await?;
            members.push(Member {
                strategy,
                sampler,
                job: view.id,
            });
        }
    }
    let id = Uuid::new_v4();
    let stored = Stored {
        scene: valid.scene_name.clone(),
        settings: valid.settings.clone(),
        reference,
        reference_job,
        jobs: members,
        skipped,
    };
    let body = serde_json::to_value(&stored).map_err(anyhow::Error::from)?;
    state.store.insert_comparison(id, now, &body).await?;
    tracing::info!(%id, jobs = stored.jobs.len(), "comparison queued");
    let view = view_of(&state, id, stored, now).await?;
    Ok(routes::created(
        &format!("/v1/comparisons/{id}"),
        Json(view),
    ))
}

/// A member's job state.
#[derive(Serialize)]
struct MemberView {
    strategy: Strategy,
    sampler: SamplerKind,
    job: Uuid,
    status: Status,
    spp: u32,
}

/// A comparison as the API shows it.
#[derive(Serialize)]
struct ComparisonView {
    id: Uuid,
    created_at: String,
    /// `queued` until a job starts, `running` until all have ended, then
    /// `completed` if every job completed, else `failed` or `canceled`.
    status: Status,
    scene: Option<String>,
    settings: Settings,
    reference: ReferenceSpec,
    reference_job: Option<Uuid>,
    skipped: Vec<String>,
    jobs: Vec<MemberView>,
    /// The completed combinations, most efficient first.
    rows: Vec<Row>,
    links: Links,
}

#[derive(Serialize)]
struct Links {
    #[serde(rename = "self")]
    this: String,
    report_svg: String,
}

async fn load(state: &AppState, raw: &str) -> Result<(Uuid, Stored, i64), ApiError> {
    let not_found = || ApiError::NotFound {
        code: "comparison_not_found",
        message: format!("no comparison with id {raw:?}"),
    };
    let id: Uuid = raw.parse().map_err(|_| not_found())?;
    let (body, created) = state.store.comparison(id).await?.ok_or_else(not_found)?;
    let stored: Stored = serde_json::from_value(body).map_err(anyhow::Error::from)?;
    Ok((id, stored, created))
}

async fn view_of(
    state: &AppState,
    id: Uuid,
    stored: Stored,
    created: i64,
) -> Result<ComparisonView, ApiError> {
    let mut jobs = Vec::new();
    let mut rows = Vec::new();
    let mut statuses = Vec::new();
    if let Some(r) = stored.reference_job {
        statuses.push(routes::view(state, r).await?.status);
    }
    for m in &stored.jobs {
        let v = routes::view(state, m.job).await?;
        statuses.push(v.status);
        if v.status == Status::Completed {
            let series = routes::series_of(state, &v).await?;
            if let Some(last) = series.last() {
                rows.push(Row::of(&series, last, v.progress.spp, None));
            }
        }
        jobs.push(MemberView {
            strategy: m.strategy,
            sampler: m.sampler,
            job: m.job,
            status: v.status,
            spp: v.progress.spp,
        });
    }
    rank(&mut rows);
    let status = if statuses.iter().all(|s| *s == Status::Queued) {
        Status::Queued
    } else if statuses.iter().any(|s| !s.is_terminal()) {
        Status::Running
    } else if statuses.iter().all(|s| *s == Status::Completed) {
        Status::Completed
    } else if statuses.contains(&Status::Failed) {
        Status::Failed
    } else {
        Status::Canceled
    };
    let base = format!("/v1/comparisons/{id}");
    Ok(ComparisonView {
        id,
        created_at: rfc3339(created),
        status,
        scene: stored.scene,
        settings: stored.settings,
        reference: stored.reference,
        reference_job: stored.reference_job,
        skipped: stored.skipped,
        jobs,
        rows,
        links: Links {
            report_svg: format!("{base}/report.svg"),
            this: base,
        },
    })
}

pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let (id, stored, created) = load(&state, &id).await?;
    let view = view_of(&state, id, stored, created).await?;
    Ok(Json(
        serde_json::to_value(view).map_err(anyhow::Error::from)?,
    ))
}

/// Error against time for every combination so far.
pub async fn svg(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let (_, stored, _) = load(&state, &id).await?;
    let mut all = Vec::new();
    for m in &stored.jobs {
        let v = routes::view(&state, job_id(&m.job.to_string())?).await?;
        all.push(routes::series_of(&state, &v).await?);
    }
    let title = format!(
        "{}: RMSE against render time",
        stored.scene.as_deref().unwrap_or("comparison")
    );
    Ok(routes::svg_response(crate::report::svg::plot(&all, &title)))
}
