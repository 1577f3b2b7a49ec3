//! The queue and the workers. Each worker claims a job from the store, then
//! parses, builds and renders it on a blocking thread inside the shared rayon
//! pool; the render's observer publishes progress and frames through watch
//! channels (latest wins), each frame encoded once for every client.

use super::model::{now_ms, rfc3339, ErrorView, JobFailure, JobView, ProgressView, Status};
use super::reference;
use super::state::Inner;
use super::store::{Claimed, Finish};
use super::AppState;
use crate::render::{self, Film, Image, Observer, PassOptions, Progress, Settings};
use crate::report::{EfficiencyBasis, Series};
use crate::scene::{BuildLimits, Loaded, SceneSource};
use bytes::Bytes;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use uuid::Uuid;

/// One published frame: the PNG encoded once, the EXR on first request.
pub struct Frame {
    /// 1, 2, ... within the job's run.
    pub seq: u64,
    pub spp: u32,
    pub png: Bytes,
    mean: Image,
    exr: OnceLock<Result<Bytes, String>>,
}

impl Frame {
    pub fn new(seq: u64, spp: u32, mean: Image) -> Result<Frame, crate::image::ImageError> {
        let png = Bytes::from(crate::image::encode_png(&mean, 0.0)?);
        Ok(Frame {
            seq,
            spp,
            png,
            mean,
            exr: OnceLock::new(),
        })
    }

    /// The EXR of the frame, encoded by the first caller (call from a
    /// blocking thread).
    pub fn exr_blocking(&self) -> Result<Bytes, String> {
        self.exr
            .get_or_init(|| {
                crate::image::encode_exr(&self.mean)
                    .map(Bytes::from)
                    .map_err(|e| e.to_string())
            })
            .clone()
    }

    pub fn exr_ready(&self) -> Option<Bytes> {
        self.exr.get().and_then(|r| r.as_ref().ok().cloned())
    }
}

/// A job that is not finished: queued or running. Streams subscribe here.
pub struct Live {
    pub id: Uuid,
    pub cancel: AtomicBool,
    pub state: watch::Sender<JobView>,
    pub frame: watch::Sender<Option<Arc<Frame>>>,
    /// The convergence series of the current run.
    pub series: Mutex<Series>,
    /// The scene as parsed at submission (and the bytes of its text that
    /// count against the server's budget for held scenes), for the worker.
    prepared: Mutex<Option<(Arc<Loaded>, usize)>>,
}

impl Live {
    pub fn new(view: JobView) -> Arc<Live> {
        Arc::new(Live {
            id: view.id,
            cancel: AtomicBool::new(false),
            series: Mutex::new(empty_series(&view)),
            state: watch::Sender::new(view),
            frame: watch::Sender::new(None),
            prepared: Mutex::new(None),
        })
    }

    /// Keeps the parsed scene for the worker (`bytes` already counted).
    pub fn hold_prepared(&self, loaded: Arc<Loaded>, bytes: usize) {
        *self.prepared.lock().unwrap_or_else(|e| e.into_inner()) = Some((loaded, bytes));
    }

    /// Takes the parsed scene, if one is held.
    pub fn take_prepared(&self, state: &AppState) -> Option<Arc<Loaded>> {
        let held = self
            .prepared
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        held.map(|(l, bytes)| {
            state.held_bytes.fetch_sub(bytes, Ordering::Relaxed);
            l
        })
    }

    /// Lets go of the parsed scene (the job ended or left memory).
    pub fn drop_prepared(&self, state: &AppState) {
        drop(self.take_prepared(state));
    }

    /// A copy of the series so far.
    pub fn series(&self) -> Series {
        self.series
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

/// The series of a job before its first pass.
pub fn empty_series(view: &JobView) -> Series {
    Series {
        strategy: view.settings.strategy,
        sampler: view.settings.sampler,
        control_variate: view.settings.control_variate,
        efficiency_basis: if view.reference.is_some() {
            EfficiencyBasis::TrueRelMse
        } else {
            EfficiencyBasis::EstimatedRelMse
        },
        points: Vec::new(),
        overhead_s: 0.0,
    }
}

/// A new series point once the render time has grown by this factor, so a
/// long job keeps a few hundred points, evenly spaced on the log-log plot.
const POINT_SPACING: f64 = 1.02;

/// Gets a frame's EXR without blocking the async thread.
pub async fn exr_of(frame: Arc<Frame>) -> Result<Bytes, super::error::ApiError> {
    if let Some(b) = frame.exr_ready() {
        return Ok(b);
    }
    tokio::task::spawn_blocking(move || frame.exr_blocking())
        .await?
        .map_err(|e| super::error::ApiError::Internal(anyhow::anyhow!(e)))
}

/// Runs jobs until the server stops.
pub async fn worker(state: AppState, n: usize) {
    let mut stop = state.shutdown.subscribe();
    let mut ran = false;
    loop {
        if *stop.borrow() {
            break;
        }
        match state.store.claim_next(now_ms()).await {
            Ok(Some(job)) => {
                run_job(&state, job).await;
                ran = true;
            }
            Ok(None) => {
                if std::mem::take(&mut ran) {
                    // The queue is empty: whatever the last jobs freed
                    // (after their own trim) goes back to the OS too.
                    let _ = tokio::task::spawn_blocking(trim_heap).await;
                }
                tokio::select! {
                    _ = state.wake.notified() => {}
                    _ = stop.changed() => {}
                    // A safety net: a missed wake-up costs at most this.
                    _ = tokio::time::sleep(Duration::from_secs(2)) => {}
                }
            }
            Err(e) => {
                tracing::error!(worker = n, error = format!("{e:#}"), "cannot claim a job");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
    tracing::debug!(worker = n, "worker stopped");
}

/// How a render ended, as seen from the blocking thread (or, in a farm,
/// from the merged batches).
pub(super) enum Ran {
    Done {
        film: Box<Film>,
        progress: Progress,
        cancelled: bool,
        observer: Box<JobObserver>,
    },
    Failed(JobFailure),
}

async fn run_job(state: &AppState, job: Claimed) {
    let id = job.id;
    let live = match state.live_or_load(id).await {
        Ok(l) => l,
        Err(e) => {
            tracing::error!(%id, error = format!("{e:#}"), "cannot load a claimed job");
            return;
        }
    };
    let started = now_ms();
    live.state.send_modify(|v| {
        v.status = Status::Running;
        v.started_at = Some(rfc3339(started));
        v.attempts += 1;
        v.frames = 0;
        v.progress = ProgressView::queued(&job.settings);
        v.error_estimate = None;
    });
    {
        let fresh = empty_series(&live.state.borrow());
        *live.series.lock().unwrap_or_else(|e| e.into_inner()) = fresh;
    }
    tracing::info!(%id, "job started");
    // A reference job's state decides whether its image can be used.
    let ref_status = match job.reference.as_ref().and_then(|r| r.depends_on()) {
        Some(ref_id) => match state.store.status(ref_id).await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(%id, error = format!("{e:#}"), "cannot read the reference job");
                None
            }
        },
        None => None,
    };

    let observer = JobObserver::new(state, &live, &job.settings);
    let reference = match &job.reference {
        None => Ok(None),
        Some(spec) => reference::load(&state.store, spec, ref_status)
            .await
            .map(Some)
            .map_err(|e| e.to_string()),
    };
    let scene = SceneToRun {
        prepared: live.take_prepared(state),
        text: job.scene,
        limits: state.config.build_limits(),
    };
    let pool = state.pool.clone();
    let pass_seconds = state.config.frame_interval.as_secs_f64().clamp(0.02, 0.25);
    let settings = job.settings;
    let live2 = live.clone();
    let handle = tokio::task::spawn_blocking(move || {
        let run = AssertUnwindSafe(move || {
            pool.install(|| execute(scene, &settings, reference, pass_seconds, observer, &live2))
        });
        let ran = std::panic::catch_unwind(run).unwrap_or_else(|panic| {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            tracing::error!(%id, panic = msg, "the render panicked");
            Ran::Failed(JobFailure {
                code: "internal".into(),
                message: "the render failed unexpectedly".into(),
            })
        });
        // The scene is gone: give its memory back.
        trim_heap();
        ran
    });
    let ran = save_progress_until_done(state, &live, handle).await;
    finish_job(state, &live, ran).await;
}

/// While the render runs, saves its progress now and then so a listing
/// shows it; returns how the render ended.
async fn save_progress_until_done(
    state: &AppState,
    live: &Live,
    mut handle: tokio::task::JoinHandle<Ran>,
) -> Ran {
    let id = live.id;
    let mut rx = live.state.subscribe();
    let mut last_save = Instant::now();
    let ran = loop {
        tokio::select! {
            r = &mut handle => break r,
            changed = rx.changed() => {
                if changed.is_err() { continue; }
                if last_save.elapsed() >= Duration::from_secs(1) {
                    last_save = Instant::now();
                    let v = rx.borrow_and_update().clone();
                    if let Err(e) = state.store.update_progress(id, &v.progress, v.error_estimate, &v.warnings, v.frames).await {
                        tracing::warn!(%id, error = format!("{e:#}"), "cannot save progress");
                    }
                }
            }
        }
    };
    ran.unwrap_or_else(|e| {
        tracing::error!(%id, error = %e, "the render task died");
        Ran::Failed(JobFailure {
            code: "internal".into(),
            message: "the render failed unexpectedly".into(),
        })
    })
}

/// A job's scene as the worker gets it: parsed at submission when that is
/// still held in memory, else its stored text, parsed here.
struct SceneToRun {
    prepared: Option<Arc<Loaded>>,
    text: String,
    limits: BuildLimits,
}

impl SceneToRun {
    fn load(self) -> Result<Loaded, crate::scene::SceneError> {
        match self.prepared {
            // Shared by a comparison's jobs: the last one takes it whole.
            Some(p) => Ok(Arc::try_unwrap(p).unwrap_or_else(|shared| (*shared).clone())),
            None => SceneSource::from_json(&self.text)?.load(&self.limits),
        }
    }
}

/// Load (if not loaded), build and render: everything CPU-bound, on the
/// rayon pool.
fn execute(
    scene: SceneToRun,
    settings: &Settings,
    reference: Result<Option<Image>, String>,
    pass_seconds: f64,
    mut observer: JobObserver,
    live: &Live,
) -> Ran {
    let fail = |code: &str, message: String| {
        Ran::Failed(JobFailure {
            code: code.into(),
            message,
        })
    };
    if live.cancel.load(Ordering::Relaxed) || observer.inner.stopping.load(Ordering::Relaxed) {
        return Ran::Done {
            film: Box::new(Film::new(1, 1)),
            progress: Progress::default(),
            cancelled: true,
            observer: Box::new(observer),
        };
    }
    let built = match scene.load().and_then(Loaded::build) {
        Ok(s) => s,
        Err(e) => return fail("invalid_scene", e.under("/scene").to_string()),
    };
    let (w, h) = settings
        .resolution
        .map_or((built.camera.width, built.camera.height), |[w, h]| (w, h));
    match reference {
        Err(message) => return fail("reference_unavailable", message),
        Ok(Some(img)) if (img.width, img.height) != (w, h) => {
            return fail(
                "reference_unavailable",
                format!(
                    "the reference is {}×{} but the render is {w}×{h}",
                    img.width, img.height
                ),
            )
        }
        Ok(r) => observer.reference = r.map(Arc::new),
    }
    let warnings = render::warnings(&built, settings);
    live.state.send_modify(|v| v.warnings = warnings);
    let out = render::render(
        &built,
        settings,
        &PassOptions {
            pass_seconds,
            ..PassOptions::default()
        },
        &mut observer,
    );
    Ran::Done {
        film: Box::new(out.film),
        progress: out.progress,
        cancelled: out.cancelled,
        observer: Box::new(observer),
    }
}

/// How a run ends, as it is recorded.
struct Outcome {
    status: Status,
    failure: Option<JobFailure>,
    progress: ProgressView,
    estimate: Option<ErrorView>,
    has_image: bool,
    frames: u64,
}

/// The failure of a job whose files could not be written.
fn storage_failure(what: &str, e: &anyhow::Error) -> JobFailure {
    JobFailure {
        code: "storage_unavailable".into(),
        message: format!("{what} could not be written to the data folder: {e:#}"),
    }
}

/// A farm's end files could not be written before the server stopped:
/// the database was away. The job stays running there, and the next
/// server ends it from its merged batches.
#[derive(Debug)]
struct Interrupted;

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the server stopped while the database was away")
    }
}

impl std::error::Error for Interrupted {}

/// Writes one of a job's end files. A farm's database away for a while
/// (connections lost, refused, timing out) is waited out with backoff —
/// a job is not failed for it — unless the server stops first
/// ([`Interrupted`]). Any other error is the job's.
async fn put_end_file(state: &AppState, key: &str, bytes: Vec<u8>) -> anyhow::Result<()> {
    if !state.store.is_farm() {
        return state.store.put_file(key, bytes).await;
    }
    let mut stop = state.shutdown_signal();
    let mut wait = Duration::from_millis(200);
    loop {
        match state.store.put_file(key, bytes.clone()).await {
            Ok(()) => return Ok(()),
            Err(e) if super::farm::is_transient(&e) => {
                tracing::warn!(
                    key,
                    error = format!("{e:#}"),
                    "the database is away; retrying"
                );
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = stop.wait_for(|s| *s) => return Err(Interrupted.into()),
                }
                wait = (wait * 2).min(Duration::from_secs(5));
            }
            Err(e) => return Err(e),
        }
    }
}

/// Ends a run: requeued when the server stopped it; otherwise its files
/// are saved and its end recorded — `failed` when a file cannot be
/// written, never a `completed` without its image.
pub(super) async fn finish_job(state: &AppState, live: &Arc<Live>, ran: Ran) {
    let id = live.id;
    let user_cancel = live.cancel.load(Ordering::Relaxed);
    if matches!(ran, Ran::Done { cancelled: true, .. } if !user_cancel) {
        requeue(state, live).await;
        return;
    }
    let mut outcome = match ran {
        Ran::Failed(failure) => {
            tracing::warn!(%id, code = failure.code, message = failure.message, "job failed");
            let v = live.state.borrow();
            Outcome {
                status: Status::Failed,
                failure: Some(failure),
                progress: v.progress.clone(),
                estimate: None,
                has_image: false,
                frames: v.frames,
            }
        }
        Ran::Done {
            film,
            progress,
            cancelled,
            observer,
        } => match finished_render(state, live, film, &progress, cancelled, &observer).await {
            Some(o) => o,
            None => return interrupted(state, live),
        },
    };
    if let Err(e) = save_report(state, live).await {
        if e.is::<Interrupted>() {
            return interrupted(state, live);
        }
        tracing::error!(%id, error = format!("{e:#}"), "cannot save the report");
        if outcome.status != Status::Failed {
            outcome.status = Status::Failed;
            outcome.failure = Some(storage_failure("the report", &e));
        }
    }
    if outcome.status != Status::Completed {
        // Nothing is left to wait for.
        outcome.progress.eta_s = None;
    }
    record(state, live, outcome).await;
}

/// A farm's job whose end could not be written before the server
/// stopped: it stays running in the database (its merged film is there)
/// and leaves this server's memory.
fn interrupted(state: &AppState, live: &Live) {
    tracing::warn!(id = %live.id, "stopping before the job's end could be written; the next server ends it");
    forget(state, live.id);
}

/// The server is stopping: the job starts again next time.
async fn requeue(state: &AppState, live: &Live) {
    let id = live.id;
    tracing::info!(%id, "job requeued (shutdown)");
    if let Err(e) = state.store.requeue(id).await {
        // The next start requeues it anyway (it is still running there).
        tracing::error!(%id, error = %e, "cannot requeue");
    }
    live.state.send_modify(|v| {
        v.status = Status::Queued;
        v.started_at = None;
    });
    forget(state, id);
}

/// The outcome of a render that ran: completed or canceled, with its final
/// image saved (or failed, when it cannot be).
async fn finished_render(
    state: &AppState,
    live: &Arc<Live>,
    film: Box<Film>,
    progress: &Progress,
    cancelled: bool,
    observer: &JobObserver,
) -> Option<Outcome> {
    let id = live.id;
    let mut status = if cancelled {
        Status::Canceled
    } else {
        Status::Completed
    };
    let mut pv = if progress.passes > 0 {
        ProgressView::from_render(progress, &observer.settings)
    } else {
        observer.progress.clone()
    };
    if status == Status::Completed {
        pv.fraction = 1.0;
        pv.eta_s = Some(0.0);
    }
    let seq = observer.seq;
    let (mut failure, mut estimate, mut has_image, mut frames) = (None, None, false, seq);
    match save_final_image(state, live, film, seq).await {
        Ok(Some(err)) => {
            estimate = err;
            has_image = true;
            frames = seq + 1;
            state
                .metrics
                .frames_published
                .fetch_add(1, Ordering::Relaxed);
        }
        Ok(None) => {}
        Err(e) if e.is::<Interrupted>() => return None,
        Err(e) => {
            tracing::error!(%id, error = format!("{e:#}"), "cannot save the final image");
            status = Status::Failed;
            failure = Some(storage_failure("the final image", &e));
        }
    }
    tracing::info!(%id, status = status.as_str(), spp = progress.spp, "job finished");
    live.state.send_modify(|v| v.frames = frames);
    Some(Outcome {
        status,
        failure,
        progress: pv,
        estimate,
        has_image,
        frames,
    })
}

/// Writes the final PNG and EXR (files first; the store says they exist
/// after), and publishes the last frame. `Ok(None)`: there were no pixels.
async fn save_final_image(
    state: &AppState,
    live: &Arc<Live>,
    film: Box<Film>,
    seq: u64,
) -> anyhow::Result<Option<Option<ErrorView>>> {
    let has_pixels = film.spp > 0 || film.chunk_spp.iter().any(|c| *c > 0);
    if !has_pixels {
        return Ok(None);
    }
    let (frame, err, exr) = tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
        let snap = film.snapshot();
        let err = ErrorView::from_estimate(snap.error());
        let frame = Arc::new(Frame::new(seq + 1, film.spp, snap.mean)?);
        let exr = frame.exr_blocking().map_err(|e| anyhow::anyhow!(e))?;
        Ok((frame, err, exr))
    })
    .await??;
    let id = live.id;
    put_end_file(state, &format!("jobs/{id}/image.png"), frame.png.to_vec()).await?;
    put_end_file(state, &format!("jobs/{id}/image.exr"), exr.to_vec()).await?;
    live.frame.send_replace(Some(frame));
    Ok(Some(err))
}

/// Records the end in the store, then in memory. A store that cannot be
/// written (full, read-only) does not leave the job stuck: the end shows
/// at once from memory (so streams end and reads are true), and the
/// record is retried until it lands (or, if the server stops first, the
/// next start runs the job again).
async fn record(state: &AppState, live: &Arc<Live>, o: Outcome) {
    let id = live.id;
    let now = now_ms();
    let warnings = live.state.borrow().warnings.clone();
    let show = |o: &Outcome| {
        live.state.send_modify(|v| {
            v.status = o.status;
            v.error = o.failure.clone();
            v.progress = o.progress.clone();
            if o.estimate.is_some() {
                v.error_estimate = o.estimate;
            }
            v.has_image = o.has_image;
            v.frames = o.frames;
            v.finished_at = Some(rfc3339(now));
        })
    };
    let write = move |state: AppState, o: &Outcome| {
        let (status, estimate, frames, has_image) = (o.status, o.estimate, o.frames, o.has_image);
        let (progress, failure, warnings) =
            (o.progress.clone(), o.failure.clone(), warnings.clone());
        async move {
            let f = Finish {
                status,
                progress: &progress,
                error_estimate: estimate,
                warnings: &warnings,
                error: failure.as_ref(),
                frames,
                has_image,
                at: now,
            };
            state.store.finish(id, &f).await
        }
    };
    match write(state.clone(), &o).await {
        Ok(()) => {
            show(&o);
            forget(state, id);
        }
        Err(e) => {
            tracing::error!(%id, error = format!("{e:#}"), "cannot record the end of a job; retrying");
            show(&o);
            let state = state.clone();
            tokio::spawn(async move {
                let mut stop = state.shutdown_signal();
                let mut wait = Duration::from_millis(200);
                loop {
                    tokio::select! {
                        _ = tokio::time::sleep(wait) => {}
                        _ = stop.wait_for(|s| *s) => return,
                    }
                    match write(state.clone(), &o).await {
                        Ok(()) => {
                            tracing::info!(%id, "the end of the job is recorded");
                            forget(&state, id);
                            return;
                        }
                        Err(e) => {
                            tracing::warn!(%id, error = format!("{e:#}"), "still cannot record the end of a job");
                            wait = (wait * 2).min(Duration::from_secs(5));
                        }
                    }
                }
            });
        }
    }
}

/// The job's end is recorded: it leaves memory.
fn forget(state: &AppState, id: Uuid) {
    state
        .metrics
        .running_samples_per_s
        .lock()
        .map(|mut m| m.remove(&id))
        .ok();
    state.remove_live(id);
}

/// Keeps the run's series with the job's images, for `GET .../report`.
async fn save_report(state: &AppState, live: &Live) -> anyhow::Result<()> {
    let series = serde_json::to_vec(&live.series())?;
    put_end_file(state, &format!("jobs/{}/report.json", live.id), series).await
}

/// The stored series of a finished job, if it was saved.
pub async fn stored_series(state: &AppState, id: Uuid) -> anyhow::Result<Option<Series>> {
    match state
        .store
        .get_file(&format!("jobs/{id}/report.json"))
        .await?
    {
        Some(b) => Ok(Some(serde_json::from_slice(&b)?)),
        None => Ok(None),
    }
}

/// Writes a file whole or not at all: into a temporary file beside it,
/// synced to disk, renamed over `path`, and the folder synced, so a crash
/// or a full disk never leaves half a file under the final name.
pub fn write_durable(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp", Uuid::new_v4().simple()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return written;
    }
    // The rename itself is durable once the folder is synced.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Gives the heap's free pages back to the OS (glibc keeps them
/// otherwise: a 2 GB parse would stay 2 GB of resident memory).
pub fn trim_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only releases free memory of the allocator; it
    // takes no pointers and is safe to call from any thread.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// The server's observer of one render.
pub struct JobObserver {
    inner: Arc<Inner>,
    live: Arc<Live>,
    settings: Settings,
    interval: Duration,
    last_frame: Option<Instant>,
    seq: u64,
    last_paths: u64,
    progress: ProgressView,
    error: Option<ErrorView>,
    /// What the true error is measured against.
    reference: Option<Arc<Image>>,
    /// Seconds this observer spent (snapshots, errors, encoding), taken out
    /// of the series' render time.
    overhead_s: f64,
    /// Render time of the series' last point.
    last_point_s: f64,
}

impl JobObserver {
    pub(super) fn new(state: &AppState, live: &Arc<Live>, settings: &Settings) -> JobObserver {
        JobObserver {
            inner: state.0.clone(),
            live: live.clone(),
            settings: settings.clone(),
            interval: state.config.frame_interval,
            last_frame: None,
            seq: 0,
            last_paths: 0,
            progress: ProgressView::queued(settings),
            error: None,
            reference: None,
            overhead_s: 0.0,
            last_point_s: 0.0,
        }
    }

    /// What the true error of the series is measured against.
    pub(super) fn set_reference(&mut self, reference: Option<Image>) {
        self.reference = reference.map(Arc::new);
    }
}

impl Observer for JobObserver {
    fn on_pass(&mut self, p: &Progress, film: &Film) {
        let t0 = Instant::now();
        let done = p.spp_target.is_some_and(|t| p.spp >= t) || p.target_met == Some(true);
        let due = self.last_frame.is_none_or(|t| t.elapsed() >= self.interval);
        let seconds = (p.seconds - self.overhead_s).max(1e-9);
        let record =
            self.last_point_s == 0.0 || done || seconds >= POINT_SPACING * self.last_point_s;
        let snap = (record || due && !done).then(|| film.snapshot());
        if let (true, Some(snap)) = (record, &snap) {
            let mut point =
                crate::report::series::point_of(p, seconds, snap, self.reference.as_deref());
            point.samples_per_s = p.paths as f64 / seconds;
            self.last_point_s = seconds;
            let mut series = self.live.series.lock().unwrap_or_else(|e| e.into_inner());
            series.points.push(point);
        }
        self.progress = ProgressView::from_render(p, &self.settings);
        let m = &self.inner.metrics;
        m.samples_total
            .fetch_add(p.paths.saturating_sub(self.last_paths), Ordering::Relaxed);
        self.last_paths = p.paths;
        if let Ok(mut rates) = m.running_samples_per_s.lock() {
            rates.insert(self.live.id, p.samples_per_s);
        }
        // The last pass's frame is published by the job's end, with the
        // final image.
        let mut frame = None;
        if let (true, false, Some(snap)) = (due, done, snap) {
            self.error = ErrorView::from_estimate(snap.error());
            match Frame::new(self.seq + 1, film.spp, snap.mean) {
                Ok(f) => {
                    self.seq += 1;
                    self.last_frame = Some(Instant::now());
                    frame = Some(Arc::new(f));
                    m.frames_published.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => tracing::warn!(id = %self.live.id, error = %e, "cannot encode a frame"),
            }
        }
        let (progress, error, seq) = (self.progress.clone(), self.error, self.seq);
        if let Some(f) = frame {
            self.live.frame.send_replace(Some(f));
        }
        self.live.state.send_modify(|v| {
            v.progress = progress;
            v.error_estimate = error;
            v.frames = seq;
            v.has_image = seq > 0;
        });
        let spent = t0.elapsed().as_secs_f64();
        self.overhead_s += spent;
        self.live
            .series
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .overhead_s += spent;
    }

    fn cancelled(&self) -> bool {
        self.live.cancel.load(Ordering::Relaxed) || self.inner.stopping.load(Ordering::Relaxed)
    }
}
