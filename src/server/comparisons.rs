//! `/v1/comparisons`: `radiant compare` over HTTP. A comparison is a set of
//! ordinary jobs — one per strategy × sampler, all with the same scene and
//! budget and the same reference — plus, when the request names no
//! reference, a reference job (a long MIS + Sobol render) that the others
//! wait for. Its table and plot are computed from the jobs' reports, so the
//! jobs can be followed, streamed and canceled like any other.

use super::error::ApiError;
use super::http::parse_json;
use super::http::{created, svg_response, JsonBody, PathText};
use super::model::{now_ms, rfc3339, Status};
use super::reference::{self, ReferenceSpec};
use super::submit::{self, Valid};
use super::AppState;
use crate::render::{SamplerKind, Settings, Strategy};
use crate::report::ranking::{applicable, rank, reference_settings, Row};
use axum::extract::State;
use axum::response::Response;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use serde_json::Value;
use uuid::Uuid;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/comparisons", post(create))
        .route("/v1/comparisons/{id}", get(get_one))
        .route("/v1/comparisons/{id}/report.svg", get(svg))
}

/// The request: a job request's scene, settings (whose `spp` and/or
/// `time_limit_s` are every combination's budget) and priority, plus what
/// to compare.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ComparisonRequest<'a> {
    #[serde(borrow)]
    scene: &'a RawValue,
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

/// A checked request: the scene and settings as for one job, and what
/// the comparison runs.
struct Plan {
    valid: Valid,
    strategies: Vec<Strategy>,
    samplers: Vec<SamplerKind>,
    skipped: Vec<String>,
    /// The request's reference, or None: render one of `reference_spp`.
    reference: Option<ReferenceSpec>,
    reference_spp: u32,
}

impl Plan {
    fn jobs(&self) -> usize {
        self.strategies.len() * self.samplers.len() + usize::from(self.reference.is_none())
    }
}

/// `POST /v1/comparisons`.
async fn create(State(state): State<AppState>, body: JsonBody) -> Result<Response, ApiError> {
    state.refuse_if_stopping()?;
    let max_spp = state.config.limits.max_spp;
    let plan = submit::parse_blocking(&state, body.0, move |body, limits, build| {
        let req: ComparisonRequest = parse_json(body)?;
        let valid = submit::check(
            req.scene,
            req.settings.as_ref(),
            req.priority,
            None,
            limits,
            build,
        )?;
        plan(req, valid, max_spp)
    })
    .await?;
    if let Some(r) = &plan.reference {
        reference::check(&state, r, plan.valid.resolution).await?;
    }
    state.check_queue_room(plan.jobs()).await?;
    let stored = queue(&state, plan).await?;
    let id = Uuid::new_v4();
    let now = now_ms();
    let body = serde_json::to_value(&stored).map_err(anyhow::Error::from)?;
    state.store.insert_comparison(id, now, &body).await?;
    tracing::info!(%id, jobs = stored.jobs.len(), "comparison queued");
    let view = view_of(&state, id, stored, now).await?;
    Ok(created(&format!("/v1/comparisons/{id}"), Json(view)))
}

/// Which strategies and samplers run, which are skipped and why, and the
/// reference: checks that need no store.
fn plan(req: ComparisonRequest, valid: Valid, max_spp: u32) -> Result<Plan, ApiError> {
    let (strategies, mut skipped) = applicable(&req.strategies, valid.loaded.point_lights());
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
        if reference_spp == 0 || reference_spp > max_spp {
            return Err(ApiError::unprocessable(
                "limit_exceeded",
                "/reference_spp",
                format!("reference_spp must be between 1 and this server's limit of {max_spp}"),
            ));
        }
    } else if req.reference_spp.is_some() {
        return Err(invalid(
            "/reference_spp",
            "reference_spp is for a reference the comparison renders; this one names its own reference",
        ));
    }
    Ok(Plan {
        valid,
        strategies,
        samplers,
        skipped,
        reference: req.reference,
        reference_spp,
    })
}

/// Queues the comparison's jobs: the reference job first (one priority
/// higher) when it renders its own, then one per combination. Every job
/// gets the scene parsed at submission.
async fn queue(state: &AppState, plan: Plan) -> Result<Stored, ApiError> {
    let Plan {
        valid,
        strategies,
        samplers,
        skipped,
        reference,
        reference_spp,
    } = plan;
    let loaded = valid.loaded.clone();
    let new_job = |settings: Settings, priority: i32, reference: Option<ReferenceSpec>| {
        valid.new_job(settings, priority, reference)
    };
    let (reference, reference_job) = match reference {
        Some(r) => (r, None),
        None => {
            let settings = reference_settings(&valid.settings, reference_spp);
            let priority = (valid.priority + 1).min(*submit::PRIORITY_RANGE.end());
            let job = new_job(settings, priority, None);
            let view = state.enqueue(job, Some(loaded.clone())).await?;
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
            let job = new_job(settings, valid.priority, Some(reference.clone()));
            let view = state.enqueue(job, Some(loaded.clone())).await?;
            members.push(Member {
                strategy,
                sampler,
                job: view.id,
            });
        }
    }
    Ok(Stored {
        scene: valid.source.bundled_name().map(str::to_string),
        settings: valid.settings.clone(),
        reference,
        reference_job,
        jobs: members,
        skipped,
    })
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
        statuses.push(state.view(r).await?.status);
    }
    for m in &stored.jobs {
        let v = state.view(m.job).await?;
        statuses.push(v.status);
        if v.status == Status::Completed {
            let series = state.series_of(&v).await?;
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

async fn get_one(
    State(state): State<AppState>,
    PathText(id): PathText,
) -> Result<Json<serde_json::Value>, ApiError> {
    let (id, stored, created) = load(&state, &id).await?;
    let view = view_of(&state, id, stored, created).await?;
    Ok(Json(
        serde_json::to_value(view).map_err(anyhow::Error::from)?,
    ))
}

/// Error against time for every combination so far.
async fn svg(State(state): State<AppState>, PathText(id): PathText) -> Result<Response, ApiError> {
    let (_, stored, _) = load(&state, &id).await?;
    let mut all = Vec::new();
    for m in &stored.jobs {
        let v = state.view(m.job).await?;
        all.push(state.series_of(&v).await?);
    }
    let title = format!(
        "{}: RMSE against render time",
        stored.scene.as_deref().unwrap_or("comparison")
    );
    Ok(svg_response(crate::report::svg::plot(&all, &title)))
}
