//! The farm's server side: it renders nothing itself (its own worker loop
//! is `worker.rs`), it follows the running jobs in the database.
//!
//! Ten times a second it reads the running jobs. For each one it keeps the
//! merged film in memory (loaded from `results` plus the batches merged
//! since when it first sees the job, so a restarted server goes on where
//! the last one stopped), takes the job's done batches at most every frame
//! interval and adds them in (see [`Farm::take_done`]: nothing is
//! rewritten per batch), and feeds the merged film to the same observer a
//! one-machine render reports to: progress, frames, the series and
//! `/events` come out as they do on one machine. Every 16 merged batches
//! (or minute) it checkpoints the film to `results` ([`Farm::checkpoint`]). Then it ends
//! the job when its samples are all merged, its time is spent with no
//! batch in flight, a cancel was asked for, or a worker could not build
//! its scene — through the same end as a one-machine render (final image,
//! report, record).
//!
//! PostgreSQL away: the loop backs off (up to 5 s) and goes on; the jobs
//! stay running, workers keep their rendered batches until they can write
//! them. A merge or checkpoint that failed may have committed: the film
//! is read back from the database before the next one. A job's end waits
//! for the database too (its files are retried; see `put_end_file`).

use super::{add_sums, encode_sums, fold, Farm, Totals};
use crate::render::{Film, Progress, Settings};
use crate::server::model::{rfc3339, JobFailure, Status};
use crate::server::reference;
use crate::server::worker::{self, JobObserver, Live, Ran};
use crate::server::AppState;
use anyhow::Context;
use std::collections::hash_map::Entry;
use std::collections::{HashMap, HashSet};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use uuid::Uuid;

/// A running job's merged film is written to `results` (and the batches
/// folded into it deleted) once this many merged batches wait in the
/// database, or [`CHECKPOINT_EVERY`] passed: a checkpoint writes one film
/// for every 16 the workers wrote, at most, and a restarted server reads
/// back at most 17 films of a job.
const CHECKPOINT_BATCHES: usize = 16;
/// The longest a merged batch waits in the database for a checkpoint.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(60);

/// A running job as the coordinator follows it.
struct Tracked {
    live: Arc<Live>,
    film: Box<Film>,
    totals: Totals,
    observer: Box<JobObserver>,
    settings: Settings,
    pixels: u64,
    merge_every: Duration,
    merged_at: Option<Instant>,
    saved_at: Instant,
    /// Merged batches folded into `film` since the last checkpoint.
    pending: Vec<i64>,
    checkpointed_at: Instant,
    /// A merge or checkpoint failed, maybe after its statement committed:
    /// the film is read back from the database before the next merge.
    stale: bool,
    /// Time spent taking and adding batches, checkpointing, and
    /// publishing frames (for the log line at the end).
    merge_time: Duration,
    checkpoint_time: Duration,
    publish_time: Duration,
}

enum End {
    Completed,
    Canceled,
    Failed(JobFailure),
}

/// Follows the farm's running jobs until the server stops.
pub async fn run(state: AppState) {
    let Some(pool) = state.store.pg().cloned() else {
        return;
    };
    let farm = Farm::new(pool);
    let mut jobs: HashMap<Uuid, Tracked> = HashMap::new();
    let mut stop = state.shutdown_signal();
    let mut wait = Duration::from_millis(100);
    let mut away = false;
    while !*stop.borrow() {
        match tick(&state, &farm, &mut jobs).await {
            Ok(()) => {
                if std::mem::take(&mut away) {
                    tracing::info!("the database is back; following the farm's jobs again");
                }
                wait = Duration::from_millis(100);
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_millis(100)) => {}
                    _ = super::stopped(&mut stop) => {}
                }
            }
            Err(e) => {
                if !away {
                    tracing::warn!(
                        error = format!("{e:#}"),
                        "cannot follow the farm's jobs; retrying with backoff"
                    );
                }
                away = true;
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = super::stopped(&mut stop) => {}
                }
                wait = (wait * 2).min(Duration::from_secs(5));
            }
        }
    }
}

async fn tick(
    state: &AppState,
    farm: &Farm,
    jobs: &mut HashMap<Uuid, Tracked>,
) -> anyhow::Result<()> {
    let running = farm.running().await?;
    let ids: HashSet<Uuid> = running.iter().filter_map(|r| r.id.parse().ok()).collect();
    jobs.retain(|id, _| ids.contains(id));
    for r in running {
        let Ok(id) = r.id.parse::<Uuid>() else {
            continue;
        };
        // Ended here, its record not written yet: the retry has it.
        if state
            .live(id)
            .is_some_and(|l| l.state.borrow().status.is_terminal())
        {
            continue;
        }
        let t = match jobs.entry(id) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(track(state, farm, id, r.started_at).await?),
        };
        if let Ok(w) = serde_json::from_str::<Vec<String>>(&r.warnings) {
            if t.live.state.borrow().warnings != w {
                t.live.state.send_modify(|v| v.warnings = w);
            }
        }
        let seconds = (r.now - r.started_at.unwrap_or(r.now)).max(0) as f64 / 1000.0;
        let time_spent = r
            .time_limit_ms
            .zip(r.started_at)
            .is_some_and(|(l, s)| r.now >= s + l);
        let mut end = if let Some(f) = &r.failure {
            Some(End::Failed(serde_json::from_str(f).unwrap_or(JobFailure {
                code: "internal".into(),
                message: f.clone(),
            })))
        } else if r.cancel_requested {
            Some(End::Canceled)
        } else {
            None
        };
        if time_spent && end.is_none() {
            // Batches no one will render now (let go of, or their worker
            // died) are dropped; the job ends when none is in flight.
            farm.abandon_stale(id).await?;
            if farm.in_flight(id).await? == 0 {
                end = Some(End::Completed);
            }
        }
        if std::mem::take(&mut t.stale) {
            if let Err(e) = reload(farm, id, t).await {
                t.stale = true;
                return Err(e);
            }
        }
        let due = end.is_some() || t.merged_at.is_none_or(|m| m.elapsed() >= t.merge_every);
        if due {
            match merge(farm, id, t).await {
                Ok(0) => {}
                Ok(_) => publish(state, t, seconds).await,
                Err(e) => {
                    t.stale = true;
                    return Err(e);
                }
            }
        }
        let target = r.spp_target.or(t.settings.target_spp().map(i64::from));
        if end.is_none() && target.is_some_and(|n| t.totals.samples >= n) {
            end = Some(End::Completed);
        }
        if t.saved_at.elapsed() >= Duration::from_secs(1) {
            t.saved_at = Instant::now();
            let v = t.live.state.borrow().clone();
            if let Err(e) = state
                .store
                .update_progress(id, &v.progress, v.error_estimate, &v.warnings, v.frames)
                .await
            {
                tracing::warn!(%id, error = format!("{e:#}"), "cannot save progress");
            }
        }
        // At the end the film is checkpointed only to be kept: otherwise
        // the end deletes `results` and the batches anyway.
        let ending = end.is_some() && state.store.keeps_results();
        let due = t.pending.len() >= CHECKPOINT_BATCHES
            || t.checkpointed_at.elapsed() >= CHECKPOINT_EVERY;
        if !t.pending.is_empty() && (ending || due) {
            if let Err(e) = checkpoint(farm, id, t).await {
                t.stale = true;
                return Err(e);
            }
        }
        if let Some(end) = end {
            if let Some(t) = jobs.remove(&id) {
                finish(state, t, end, seconds).await;
            }
        }
    }
    Ok(())
}

/// Starts following a running job: its live entry shows it running, its
/// merged film so far comes from `results`.
async fn track(
    state: &AppState,
    farm: &Farm,
    id: Uuid,
    started_at: Option<i64>,
) -> anyhow::Result<Tracked> {
    let live = state.live_or_load(id).await?;
    let fresh = live.state.borrow().status == Status::Queued;
    if fresh {
        live.state.send_modify(|v| {
            v.status = Status::Running;
            v.started_at = started_at.map(rfc3339);
            v.attempts += 1;
            v.frames = 0;
        });
        let series = worker::empty_series(&live.state.borrow());
        *live.series.lock().unwrap_or_else(|e| e.into_inner()) = series;
        tracing::info!(%id, "job started on the farm");
    }
    let view = live.state.borrow().clone();
    let [w, h] = view.resolution;
    let (film, totals, pending) = load(farm, id, w, h).await?;
    if totals.batches > 0 {
        tracing::info!(%id, samples = totals.samples, "job picked up where it was");
    }
    let mut observer = Box::new(JobObserver::new(state, &live, &view.settings));
    if let Some(spec) = &view.reference {
        let ref_status = match spec.depends_on() {
            Some(r) => state.store.status(r).await?,
            None => None,
        };
        match reference::load(&state.store, spec, ref_status).await {
            Ok(img) if (img.width, img.height) == (w, h) => observer.set_reference(Some(img)),
            Ok(img) => {
                let message = format!(
                    "the reference is {}×{} but the render is {w}×{h}",
                    img.width, img.height
                );
                fail(farm, id, "reference_unavailable", message).await?;
            }
            // The database is away: the next tick tries again (the job
            // is not failed for it).
            Err(reference::LoadError::Store(message)) => anyhow::bail!(message),
            Err(e) => fail(farm, id, "reference_unavailable", e.to_string()).await?,
        }
    }
    let merge_every = state.config.frame_interval;
    Ok(Tracked {
        live,
        film,
        totals,
        observer,
        settings: view.settings,
        pixels: w as u64 * h as u64,
        merge_every,
        merged_at: None,
        saved_at: Instant::now(),
        pending,
        checkpointed_at: Instant::now(),
        stale: false,
        merge_time: Duration::ZERO,
        checkpoint_time: Duration::ZERO,
        publish_time: Duration::ZERO,
    })
}

/// The job's merged film as stored (`results` plus the batches merged
/// since), decoded off the async threads, and the ids of those batches.
async fn load(
    farm: &Farm,
    id: Uuid,
    w: u32,
    h: u32,
) -> anyhow::Result<(Box<Film>, Totals, Vec<i64>)> {
    let stored = farm.merged(id).await?;
    tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
        let mut film = Box::new(Film::new(w, h));
        let mut totals = Totals::default();
        let mut pending = Vec::new();
        if let Some((t, sums, batches)) = stored {
            if !sums.is_empty() || t.batches > 0 {
                add_sums(&mut film, &sums).context("the stored merged film")?;
            }
            totals = t;
            fold(id, &mut film, &mut totals, &batches)?;
            pending = batches.iter().map(|b| b.id).collect();
        }
        film.set_spp(totals.samples.clamp(0, u32::MAX as i64) as u32);
        Ok((film, totals, pending))
    })
    .await?
}

/// Reads the film back after a failed merge or checkpoint.
async fn reload(farm: &Farm, id: Uuid, t: &mut Tracked) -> anyhow::Result<()> {
    let (film, totals, pending) = load(farm, id, t.film.width, t.film.height).await?;
    tracing::info!(%id, samples = totals.samples, "merged film read back from the database");
    (t.film, t.totals, t.pending) = (film, totals, pending);
    Ok(())
}

/// Takes the job's done batches and adds them to the film in memory (off
/// the async threads); how many. Nothing is written: see [`checkpoint`].
async fn merge(farm: &Farm, id: Uuid, t: &mut Tracked) -> anyhow::Result<usize> {
    let t0 = Instant::now();
    let done = farm.take_done(id).await?;
    t.merged_at = Some(Instant::now());
    if done.is_empty() {
        return Ok(0);
    }
    let mut film = std::mem::replace(&mut t.film, Box::new(Film::new(1, 1)));
    let mut totals = t.totals.clone();
    let (film, totals, done) = tokio::task::spawn_blocking(move || {
        let r = fold(id, &mut film, &mut totals, &done);
        (film, totals, r.map(|()| done))
    })
    .await?;
    t.film = film;
    let done = done?;
    t.totals = totals;
    t.pending.extend(done.iter().map(|b| b.id));
    t.merge_time += t0.elapsed();
    Ok(done.len())
}

/// Writes the film to `results` and drops the batches folded into it.
async fn checkpoint(farm: &Farm, id: Uuid, t: &mut Tracked) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let film = std::mem::replace(&mut t.film, Box::new(Film::new(1, 1)));
    let (film, bytes) = tokio::task::spawn_blocking(move || {
        let bytes = encode_sums(&film);
        (film, bytes)
    })
    .await?;
    t.film = film;
    farm.checkpoint(id, &t.totals, bytes, &t.pending).await?;
    t.pending.clear();
    t.checkpointed_at = Instant::now();
    t.checkpoint_time += t0.elapsed();
    Ok(())
}

async fn fail(farm: &Farm, id: Uuid, code: &str, message: String) -> anyhow::Result<()> {
    let failure = JobFailure {
        code: code.into(),
        message,
    };
    farm.fail_job(id, &failure).await
}

/// The merged film as the render loop's progress.
fn progress_of(t: &Tracked, seconds: f64) -> Progress {
    let paths = t.totals.samples.max(0) as u64 * t.pixels;
    Progress {
        spp: t.totals.samples.clamp(0, u32::MAX as i64) as u32,
        spp_target: t.settings.target_spp(),
        passes: t.totals.batches.clamp(0, u32::MAX as i64) as u32,
        seconds,
        samples_per_s: paths as f64 / seconds.max(1e-9),
        paths,
        rays: t.totals.rays.max(0) as u64,
        shadow_rays: t.totals.shadow_rays.max(0) as u64,
        nan_samples: t.totals.nan.max(0) as u64,
        mean_spp: t.totals.samples.max(0) as f64,
        ..Progress::default()
    }
}

/// Feeds the merged film to the job's observer (snapshot, frame, series),
/// off the async threads.
async fn publish(state: &AppState, t: &mut Tracked, seconds: f64) {
    let p = progress_of(t, seconds);
    let film = std::mem::replace(&mut t.film, Box::new(Film::new(1, 1)));
    let observer = std::mem::replace(
        &mut t.observer,
        Box::new(JobObserver::new(state, &t.live, &t.settings)),
    );
    let pool = state.pool.clone();
    let t0 = Instant::now();
    let back = tokio::task::spawn_blocking(move || {
        let (film, mut observer) = (film, observer);
        pool.install(|| crate::render::Observer::on_pass(&mut *observer, &p, &film));
        (film, observer)
    })
    .await;
    match back {
        Ok((film, observer)) => {
            t.film = film;
            t.observer = observer;
            t.publish_time += t0.elapsed();
        }
        Err(e) => tracing::error!(id = %t.live.id, error = %e, "cannot publish a frame"),
    }
}

async fn finish(state: &AppState, t: Tracked, end: End, seconds: f64) {
    let id = t.live.id;
    let progress = progress_of(&t, seconds);
    tracing::info!(
        %id,
        samples = t.totals.samples,
        batches = t.totals.batches,
        reclaimed = t.totals.reclaims,
        render_s = t.totals.render_ms as f64 / 1000.0,
        merge_s = t.merge_time.as_secs_f64(),
        checkpoint_s = t.checkpoint_time.as_secs_f64(),
        publish_s = t.publish_time.as_secs_f64(),
        "farm job ends"
    );
    let ran = match end {
        End::Failed(f) => Ran::Failed(f),
        End::Canceled | End::Completed => {
            let cancelled = matches!(end, End::Canceled);
            if cancelled {
                // A cancel asked for, not a stop of this server.
                t.live.cancel.store(true, Ordering::Relaxed);
            }
            Ran::Done {
                film: t.film,
                progress,
                cancelled,
                observer: t.observer,
            }
        }
    };
    worker::finish_job(state, &t.live, ran).await;
}
