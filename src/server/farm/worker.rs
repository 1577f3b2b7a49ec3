//! `radiant worker`: a process with no HTTP API that claims batches from
//! the database and renders them, and the same loop inside a farm's server
//! (unless `--no-render`).
//!
//! One loop per process: a batch is rendered by every thread of the
//! process's rayon pool (tiles in parallel), so one batch at a time keeps
//! them all busy. While it renders, a second task renews the lease every
//! third of it and stops the render (at its next tile) when the job stops:
//! a cancel, a failure or its end is announced by the database
//! (`LISTEN radiant_job_stop`, see `listen_for_stops`), and once a
//! second the loop asks too, for an announcement lost while the
//! listener's connection was down. A rendered batch is
//! written back by a task of its own while the loop claims and renders
//! the next one (one write in flight at most: the next write waits for
//! it), so the render threads wait only for claims.
//!
//! PostgreSQL away: claims, renewals and write-backs are retried with
//! backoff (up to 5 s apart); a batch rendered meanwhile is written once
//! the database is back, as long as no one else claimed it (its lease
//! expired). Nothing is marked failed for it.

use super::{BatchStats, Claim, Claimed, Farm, Left, Sizer};
use crate::render::{self, Observer, Scene};
use crate::scene::{BuildLimits, SceneSource};
use anyhow::Context;
use futures::FutureExt;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, watch};
use uuid::Uuid;

/// Options of `radiant worker`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The farm's PostgreSQL, e.g. postgres://radiant:secret@db:5432/radiant
    /// (the same URL as the server's `--database`).
    #[arg(long, env = "RADIANT_DATABASE_URL", hide_env_values = true)]
    pub database: String,
    /// Render threads [default: every core].
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub batches: BatchArgs,
    /// This worker's name in the batches it claims [default: host:pid].
    #[arg(long)]
    pub name: Option<String>,
    /// Where `gltf` shapes of scenes are read from: the server's asset
    /// folder, shared (e.g. over NFS) [default: none, such scenes fail].
    #[arg(long)]
    pub asset_dir: Option<PathBuf>,
    /// Most triangles in a scene.
    #[arg(long, default_value_t = super::super::Limits::default().max_triangles)]
    pub max_triangles: usize,
}

/// How batches are cut and held: shared by `serve --database` and
/// `worker`.
#[derive(Debug, Clone, clap::Args)]
pub struct BatchArgs {
    /// Aim for batches of at least this many seconds of this machine's
    /// rendering (the first batch of a job is 1 sample per pixel, to
    /// measure). Smaller: a new urgent job starts sooner and a killed
    /// worker loses less; larger: fewer claims and film uploads.
    #[arg(long, default_value_t = 2.0)]
    pub batch_s: f64,
    /// Lengthen batches (up to a minute) until claiming one and writing
    /// it back, as measured on this worker, costs at most this fraction
    /// of rendering it; 0 keeps them at `--batch-s`.
    #[arg(long, default_value_t = 0.01)]
    pub max_overhead: f64,
    /// Cut batches of exactly this many samples per pixel instead.
    #[arg(long)]
    pub batch_spp: Option<u32>,
    /// A claimed batch's lease, renewed every third of it: a worker that
    /// dies loses its batch to another after at most this long.
    #[arg(long, default_value_t = 10.0)]
    pub lease_s: f64,
}

impl Default for BatchArgs {
    fn default() -> Self {
        BatchArgs {
            batch_s: 2.0,
            max_overhead: 0.01,
            batch_spp: None,
            lease_s: 10.0,
        }
    }
}

/// What one worker loop runs with.
pub struct Options {
    pub name: String,
    pub lease: Duration,
    pub batch_s: f64,
    pub max_overhead: f64,
    pub batch_spp: Option<u32>,
    pub limits: BuildLimits,
}

impl Options {
    pub fn new(name: String, b: &BatchArgs, limits: BuildLimits) -> Options {
        let secs = |s: f64, lo: f64| {
            Duration::from_secs_f64(if s.is_finite() {
                s.clamp(lo, 3600.0)
            } else {
                lo
            })
        };
        Options {
            name,
            lease: secs(b.lease_s, 0.5),
            batch_s: b.batch_s.clamp(0.01, 3600.0),
            max_overhead: if b.max_overhead > 0.0 {
                b.max_overhead.min(1.0)
            } else {
                0.0
            },
            batch_spp: b.batch_spp.filter(|n| *n > 0),
            limits,
        }
    }
}

/// Where a worker's time went (for its summary line and the benchmark).
#[derive(Default)]
pub struct Tally {
    pub batches: AtomicU64,
    pub lost: AtomicU64,
    pub samples: AtomicU64,
    pub render_us: AtomicU64,
    pub claim_us: AtomicU64,
    /// Writing batches back: overlapped with rendering the next batch.
    pub write_us: AtomicU64,
    /// Waiting for the previous batch's write-back before the next one
    /// (the part of writing that was not overlapped).
    pub wait_us: AtomicU64,
}

impl Tally {
    fn add(c: &AtomicU64, d: Duration) {
        c.fetch_add(d.as_micros() as u64, Ordering::Relaxed);
    }

    /// One line for the log: batches, samples, and the seconds rendering,
    /// claiming and writing back.
    pub fn summary(&self) -> String {
        let s = |c: &AtomicU64| c.load(Ordering::Relaxed) as f64 / 1e6;
        format!(
            "batches={} lost={} samples={} render_s={:.3} claim_s={:.3} write_s={:.3} wait_s={:.3}",
            self.batches.load(Ordering::Relaxed),
            self.lost.load(Ordering::Relaxed),
            self.samples.load(Ordering::Relaxed),
            s(&self.render_us),
            s(&self.claim_us),
            s(&self.write_us),
            s(&self.wait_us),
        )
    }
}

/// The longest batch the overhead budget may ask for: an urgent job waits
/// at most about this long for a worker busy with another.
const LONGEST_BATCH_S: f64 = 60.0;

/// What this worker measured of a job.
#[derive(Default, Clone, Copy)]
struct Measures {
    /// Seconds per sample per pixel of rendering.
    per_spp: Option<f64>,
    /// Seconds spent claiming a batch and writing it back (a running
    /// mean), whatever the batch's size: the film moves whole.
    moving: Option<f64>,
}

/// Sizes batches from what this worker measured of each job.
struct Measured<'a> {
    opts: &'a Options,
    jobs: &'a HashMap<Uuid, Measures>,
}

impl Sizer for Measured<'_> {
    fn size(&self, job: Uuid, left: Left) -> u32 {
        if let Some(n) = self.opts.batch_spp {
            return n;
        }
        let m = self.jobs.get(&job).copied().unwrap_or_default();
        let Some(per) = m.per_spp else {
            return 1;
        };
        let spp = |secs: f64| (secs / per.max(1e-9)).floor().clamp(1.0, u32::MAX as f64) as u32;
        let mut n = spp(batch_seconds(self.opts, m.moving, left));
        if let Some(l) = left.samples {
            // No more than this worker's share of what is left, beside
            // the workers rendering the job now: a short job is spread
            // over them instead of going whole to the first that asks.
            // But not below `--batch-s`: shares of shares would end a job
            // in ever smaller batches.
            let share = l.div_ceil(left.others as u64 + 1).min(u32::MAX as u64) as u32;
            n = n
                .min(share.max(spp(self.opts.batch_s)))
                .min(l.min(u32::MAX as u64) as u32);
        }
        n
    }
}

/// How long the next batch should render: `--batch-s`, lengthened (up to
/// [`LONGEST_BATCH_S`]) until moving it costs at most `--max-overhead` of
/// its render time, and no longer than the time limit left.
fn batch_seconds(opts: &Options, moving: Option<f64>, left: Left) -> f64 {
    let mut secs = opts.batch_s;
    if let (Some(m), true) = (moving, opts.max_overhead > 0.0) {
        secs = secs.max((m / opts.max_overhead).min(LONGEST_BATCH_S));
    }
    if let Some(l) = left.seconds {
        secs = secs.min(l.max(0.0));
    }
    secs
}

/// Stops a render at its next tile.
struct Flag(Arc<AtomicBool>);
impl Observer for Flag {
    fn cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Waits `wait` (doubling up to 5 s for the next time) unless `stop`.
async fn backoff(wait: &mut Duration, stop: &mut watch::Receiver<bool>) {
    tokio::select! {
        _ = tokio::time::sleep(*wait) => {}
        _ = super::stopped(stop) => {}
    }
    *wait = (*wait * 2).min(Duration::from_secs(5));
}

/// The channel a trigger on `jobs` announces stopped jobs on (payload:
/// the job's id).
const STOP_CHANNEL: &str = "radiant_job_stop";

/// How often a render asks whether its job still runs, besides the
/// announcements.
const POLL_JOB: Duration = Duration::from_secs(1);

/// Passes on the ids of jobs the database announces stopped, until `stop`;
/// reconnects (with backoff) when the connection is lost.
async fn listen_for_stops(
    farm: Farm,
    stopped: broadcast::Sender<Uuid>,
    listening: watch::Sender<bool>,
    mut stop: watch::Receiver<bool>,
) {
    let mut wait = Duration::from_millis(100);
    while !*stop.borrow() {
        let connect = async {
            let mut l = sqlx::postgres::PgListener::connect_with(&farm.pool).await?;
            l.listen(STOP_CHANNEL).await?;
            Ok::<_, sqlx::Error>(l)
        };
        let mut l = match connect.await {
            Ok(l) => l,
            Err(e) => {
                tracing::debug!(error = %e, "cannot listen for stopped jobs; retrying");
                backoff(&mut wait, &mut stop).await;
                continue;
            }
        };
        wait = Duration::from_millis(100);
        listening.send_replace(true);
        loop {
            tokio::select! {
                n = l.try_recv() => match n {
                    Ok(Some(n)) => {
                        if let Ok(id) = n.payload().parse() {
                            let _ = stopped.send(id);
                        }
                    }
                    // The connection was lost and is back: what was
                    // announced meanwhile is lost, the polls cover it.
                    Ok(None) => {}
                    Err(e) => {
                        tracing::debug!(error = %e, "lost the listener's connection");
                        break;
                    }
                },
                _ = super::stopped(&mut stop) => return,
            }
        }
        backoff(&mut wait, &mut stop).await;
    }
}

/// Claims and renders batches until `stop` turns true; a batch being
/// rendered then is let go of (the next claimer takes it at once).
pub async fn work(
    farm: Farm,
    pool: Arc<rayon::ThreadPool>,
    opts: Arc<Options>,
    mut stop: watch::Receiver<bool>,
    tally: Arc<Tally>,
) {
    let (stops, _) = broadcast::channel(64);
    let (listening, mut heard) = watch::channel(false);
    tokio::spawn(listen_for_stops(
        farm.clone(),
        stops.clone(),
        listening,
        stop.clone(),
    ));
    // Claim once listening (or after a few seconds without: the polls
    // cover a listener that cannot connect yet).
    let _ = tokio::time::timeout(Duration::from_secs(5), heard.wait_for(|l| *l)).await;
    let mut scenes: HashMap<Uuid, Arc<Scene>> = HashMap::new();
    let mut measures: HashMap<Uuid, Measures> = HashMap::new();
    let mut wait = Duration::from_millis(100);
    let mut away = false;
    let mut writing: Option<tokio::task::JoinHandle<Option<Moved>>> = None;
    while !*stop.borrow() {
        if writing.as_ref().is_some_and(|w| w.is_finished()) {
            if let Some(Ok(Some(m))) = writing.take().and_then(|w| w.now_or_never()) {
                m.record(&mut measures);
            }
        }
        // Listening before the claim: a stop announced between the claim
        // and the render is not missed.
        let stopped_jobs = stops.subscribe();
        let t0 = Instant::now();
        let sizer = Measured {
            opts: &opts,
            jobs: &measures,
        };
        match farm.claim(&opts.name, opts.lease, &sizer).await {
            Ok(got) => {
                if std::mem::take(&mut away) {
                    tracing::info!("the database is back");
                }
                wait = Duration::from_millis(100);
                match got {
                    Claimed::Batch(c) => {
                        let claimed = t0.elapsed();
                        Tally::add(&tally.claim_us, claimed);
                        let job = c.job;
                        if scenes.len() > 4 && !scenes.contains_key(&job) {
                            scenes.clear();
                            measures.clear();
                        }
                        let ran = run_batch(
                            &farm,
                            &pool,
                            &opts,
                            &mut scenes,
                            c,
                            Halts {
                                stop: &mut stop,
                                jobs: stopped_jobs,
                            },
                            &tally,
                        );
                        match ran.await {
                            Some(done) => {
                                measures.entry(job).or_default().per_spp = Some(done.secs_per_spp);
                                // One write-back in flight at most: the
                                // next batch renders while this one goes.
                                if let Some(p) = writing.take() {
                                    let t1 = Instant::now();
                                    if let Ok(Some(m)) = p.await {
                                        m.record(&mut measures);
                                    }
                                    Tally::add(&tally.wait_us, t1.elapsed());
                                }
                                writing = Some(tokio::spawn(write_back(
                                    farm.clone(),
                                    done,
                                    claimed,
                                    stop.clone(),
                                    tally.clone(),
                                )));
                            }
                            None => {
                                scenes.remove(&job);
                            }
                        }
                    }
                    Claimed::Idle => {
                        tokio::select! {
                            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
                            _ = super::stopped(&mut stop) => {}
                        }
                    }
                }
            }
            Err(e) => {
                if !away {
                    tracing::warn!(
                        error = format!("{e:#}"),
                        "cannot claim a batch; retrying with backoff"
                    );
                }
                away = true;
                backoff(&mut wait, &mut stop).await;
            }
        }
    }
    if let Some(p) = writing {
        let _ = p.await;
    }
}

/// What moving one batch of a job cost: its claim and its write-back.
struct Moved {
    job: Uuid,
    secs: f64,
}

impl Moved {
    /// Folds this into the job's running mean (half the weight on the
    /// newest, so a database that slows down is followed within a few
    /// batches).
    fn record(&self, jobs: &mut HashMap<Uuid, Measures>) {
        let m = jobs.entry(self.job).or_default();
        m.moving = Some(m.moving.map_or(self.secs, |old| 0.5 * (old + self.secs)));
    }
}

/// A rendered batch, to be written back.
struct Rendered {
    claim: Claim,
    sums: Vec<u8>,
    stats: BatchStats,
    /// Seconds per sample per pixel it took.
    secs_per_spp: f64,
}

/// What stops a render: the worker stopping, or its job.
struct Halts<'a> {
    stop: &'a mut watch::Receiver<bool>,
    /// Jobs the database announced stopped.
    jobs: broadcast::Receiver<Uuid>,
}

/// Renders one claimed batch (None when the job cannot be rendered here or
/// the batch did not finish).
async fn run_batch(
    farm: &Farm,
    pool: &Arc<rayon::ThreadPool>,
    opts: &Options,
    scenes: &mut HashMap<Uuid, Arc<Scene>>,
    c: Claim,
    halts: Halts<'_>,
    tally: &Tally,
) -> Option<Rendered> {
    let Halts {
        stop,
        jobs: mut stopped_jobs,
    } = halts;
    let job = c.job;
    let scene = match scenes.get(&job) {
        Some(s) => s.clone(),
        None => match build_scene(farm, pool, opts, &c).await {
            Ok(s) => {
                scenes.insert(job, s.clone());
                s
            }
            Err(Failure::Transient(e)) => {
                tracing::warn!(%job, error = format!("{e:#}"), "cannot read the job's scene; letting the batch go");
                let _ = farm.release(&c).await;
                return None;
            }
            Err(Failure::Job(failure)) => {
                tracing::warn!(%job, message = failure.message, "the job's scene does not build here");
                if let Err(e) = farm.fail_job(job, &failure).await {
                    tracing::warn!(%job, error = format!("{e:#}"), "cannot record the failure");
                }
                let _ = farm.release(&c).await;
                return None;
            }
        },
    };
    if c.first == 0 && !c.reclaimed {
        let warnings = render::warnings(&scene, &c.settings);
        if let Err(e) = farm.set_warnings(job, &warnings).await {
            tracing::warn!(%job, error = format!("{e:#}"), "cannot record the render's warnings");
        }
    }
    let halt = Arc::new(AtomicBool::new(false));
    let started = Instant::now();
    let handle = {
        let (pool, scene, settings, halt) = (pool.clone(), scene, c.settings.clone(), halt.clone());
        let (first, count) = (c.first, c.count);
        tokio::task::spawn_blocking(move || {
            pool.install(|| {
                let out = render::render_samples(&scene, &settings, first, count, &Flag(halt));
                if out.cancelled {
                    return None;
                }
                let stats = BatchStats {
                    rays: out.progress.rays,
                    shadow_rays: out.progress.shadow_rays,
                    nan: out.progress.nan_samples,
                    render_ms: (out.progress.seconds * 1000.0).round() as u64,
                };
                Some((super::encode_sums(&out.film), stats))
            })
        })
    };
    tokio::pin!(handle);
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let renew_every = opts.lease / 3;
    let mut renewed = Instant::now();
    let mut polled = Instant::now();
    let mut listening = true;
    let mut stopping = false;
    let rendered = loop {
        tokio::select! {
            r = &mut handle => break r.ok().flatten(),
            _ = tick.tick() => {
                if renewed.elapsed() >= renew_every {
                    match farm.renew(&c, opts.lease).await {
                        Ok(true) => renewed = Instant::now(),
                        Ok(false) => halt.store(true, Ordering::Relaxed),
                        // Away: go on rendering; the write-back holds as
                        // long as no one claimed the batch meanwhile.
                        Err(e) => tracing::debug!(error = %e, "cannot renew the lease"),
                    }
                }
                if polled.elapsed() >= POLL_JOB {
                    polled = Instant::now();
                    match farm.should_go_on(&c).await {
                        Ok(false) => halt.store(true, Ordering::Relaxed),
                        Ok(true) => {}
                        Err(e) => tracing::debug!(error = %e, "cannot check the job"),
                    }
                }
            }
            r = stopped_jobs.recv(), if listening => match r {
                Ok(id) if id == c.job => halt.store(true, Ordering::Relaxed),
                Ok(_) => {}
                // Announcements were missed: ask at the next tick.
                Err(broadcast::error::RecvError::Lagged(_)) => {
                    polled = polled.checked_sub(POLL_JOB).unwrap_or(polled);
                }
                Err(broadcast::error::RecvError::Closed) => listening = false,
            },
            _ = super::stopped(stop), if !stopping => {
                stopping = true;
                halt.store(true, Ordering::Relaxed);
            }
        }
    };
    let render_time = started.elapsed();
    let Some((sums, stats)) = rendered else {
        if stopping {
            let _ = farm.release(&c).await;
        }
        return None;
    };
    Tally::add(&tally.render_us, render_time);
    Some(Rendered {
        secs_per_spp: render_time.as_secs_f64() / c.count.max(1) as f64,
        claim: c,
        sums,
        stats,
    })
}

/// Writes a rendered batch back, retrying with backoff while the database
/// is away (unless the worker stops meanwhile); what moving it cost (its
/// claim took `claimed`), when it went without a retry.
async fn write_back(
    farm: Farm,
    r: Rendered,
    claimed: Duration,
    mut stop: watch::Receiver<bool>,
    tally: Arc<Tally>,
) -> Option<Moved> {
    let c = &r.claim;
    let t0 = Instant::now();
    let mut wait = Duration::from_millis(100);
    let mut retried = false;
    let written = loop {
        match farm.complete(c, &r.sums, r.stats).await {
            Ok(w) => break w,
            Err(e) if *stop.borrow() => {
                tracing::warn!(error = %e, "stopping with a batch not written back; it will be rendered again");
                return None;
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot write a batch back; retrying");
                retried = true;
                backoff(&mut wait, &mut stop).await;
            }
        }
    };
    let took = t0.elapsed();
    Tally::add(&tally.write_us, took);
    if written {
        tally.batches.fetch_add(1, Ordering::Relaxed);
        tally.samples.fetch_add(c.count as u64, Ordering::Relaxed);
        tracing::debug!(job = %c.job, first = c.first, count = c.count, "batch done");
    } else {
        // Its lease expired and another worker claimed it, or the job
        // ended: the other copy (or none) counts.
        tally.lost.fetch_add(1, Ordering::Relaxed);
        tracing::info!(job = %c.job, first = c.first, count = c.count, "batch no longer ours; dropped");
    }
    // An outage's wait is not what moving a batch costs.
    (!retried).then_some(Moved {
        job: c.job,
        secs: (claimed + took).as_secs_f64(),
    })
}

enum Failure {
    /// The database is away: try again later.
    Transient(anyhow::Error),
    /// The job cannot be rendered (on this worker).
    Job(super::super::model::JobFailure),
}

async fn build_scene(
    farm: &Farm,
    pool: &Arc<rayon::ThreadPool>,
    opts: &Options,
    c: &Claim,
) -> Result<Arc<Scene>, Failure> {
    let text = farm
        .scene(c.job)
        .await
        .map_err(|e| Failure::Transient(e.into()))?
        .ok_or_else(|| Failure::Transient(anyhow::anyhow!("job {} is gone", c.job)))?;
    let (pool, limits) = (pool.clone(), opts.limits.clone());
    tokio::task::spawn_blocking(move || {
        pool.install(|| {
            SceneSource::from_json(&text)
                .and_then(|s| s.load(&limits))
                .and_then(|l| l.build())
                .map(Arc::new)
                .map_err(|e| {
                    Failure::Job(super::super::model::JobFailure {
                        code: "invalid_scene".into(),
                        message: e.under("/scene").to_string(),
                    })
                })
        })
    })
    .await
    .map_err(|e| Failure::Transient(e.into()))?
}

/// `radiant worker`: connects (waiting for the database as long as it
/// takes), then works until SIGINT/SIGTERM and prints a summary line.
pub fn run(args: WorkerArgs) -> anyhow::Result<()> {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "radiant=info".into()),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let mut builder = rayon::ThreadPoolBuilder::new().thread_name(|i| format!("render-{i}"));
    if let Some(n) = args.threads {
        builder = builder.num_threads(n);
    }
    let pool = Arc::new(builder.build().context("cannot start the render threads")?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let db = super::super::store::connect_postgres(&args.database, 4, Duration::MAX).await?;
        let name = args.name.clone().unwrap_or_else(default_name);
        let limits = BuildLimits {
            max_triangles: args.max_triangles,
            asset_root: args.asset_dir.clone().map(crate::scene::AssetRoot::new),
        };
        let opts = Arc::new(Options::new(name.clone(), &args.batches, limits));
        let (tx, rx) = watch::channel(false);
        tokio::spawn(async move {
            super::super::signal().await;
            tx.send_replace(true);
        });
        let tally = Arc::new(Tally::default());
        tracing::info!(worker = name, "radiant worker started");
        {
            use std::io::Write;
            let _ = writeln!(std::io::stdout(), "radiant: worker {name} started");
            let _ = std::io::stdout().flush();
        }
        work(Farm::new(db.clone()), pool, opts, rx, tally.clone()).await;
        db.close().await;
        use std::io::Write;
        let _ = writeln!(
            std::io::stdout(),
            "radiant: worker {name} stopped: {}",
            tally.summary()
        );
        let _ = std::io::stdout().flush();
        Ok(())
    })
}

fn default_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".into());
    format!("{host}:{}", std::process::id())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(batch_s: f64, max_overhead: f64) -> Options {
        let b = BatchArgs {
            batch_s,
            max_overhead,
            ..BatchArgs::default()
        };
        Options::new("w".into(), &b, BuildLimits::default())
    }

    const ANY: Left = Left {
        samples: None,
        seconds: None,
        others: 0,
    };

    #[test]
    fn batches_grow_until_moving_them_is_within_the_budget() {
        let o = opts(2.0, 0.01);
        // Unmeasured, or cheap to move: --batch-s.
        assert_eq!(batch_seconds(&o, None, ANY), 2.0);
        assert_eq!(batch_seconds(&o, Some(0.005), ANY), 2.0);
        // 0.1 s to move at a 1% budget: 10 s of rendering.
        assert!((batch_seconds(&o, Some(0.1), ANY) - 10.0).abs() < 1e-9);
        // A slow database does not stall urgent jobs behind hour-long batches.
        assert_eq!(batch_seconds(&o, Some(30.0), ANY), LONGEST_BATCH_S);
        // No budget: --batch-s whatever moving costs.
        assert_eq!(batch_seconds(&opts(2.0, 0.0), Some(1.0), ANY), 2.0);
        // The time limit still bounds it.
        let left = Left {
            seconds: Some(3.0),
            ..ANY
        };
        assert_eq!(batch_seconds(&o, Some(0.1), left), 3.0);
    }

    #[test]
    fn a_short_job_is_shared_with_the_workers_on_it() {
        let o = opts(2.0, 0.01);
        let job = Uuid::nil();
        let jobs = HashMap::from([(
            job,
            Measures {
                per_spp: Some(0.01),
                moving: Some(0.1),
            },
        )]);
        let sizer = Measured {
            opts: &o,
            jobs: &jobs,
        };
        // 10 s at 0.01 s per spp: 1000 spp, when no one else renders it.
        let left = |samples, others| Left {
            samples: Some(samples),
            seconds: None,
            others,
        };
        assert_eq!(sizer.size(job, left(5000, 0)), 1000);
        assert_eq!(sizer.size(job, left(124, 0)), 124);
        // Three others on it: a quarter of what is left, rounded up...
        assert_eq!(sizer.size(job, left(1250, 3)), 313);
        // ...but not less than --batch-s (2 s: 200 spp), nor than is left.
        assert_eq!(sizer.size(job, left(400, 3)), 200);
        assert_eq!(sizer.size(job, left(124, 3)), 124);
        // A job this worker has not measured: one sample per pixel.
        assert_eq!(sizer.size(Uuid::from_u128(1), left(5000, 0)), 1);
    }
}
