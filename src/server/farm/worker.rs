//! `radiant worker`: a process with no HTTP API that claims batches from
//! the database and renders them, and the same loop inside a farm's server
//! (unless `--no-render`).
//!
//! One loop per process: a batch is rendered by every thread of the
//! process's rayon pool (tiles in parallel), so one batch at a time keeps
//! them all busy. While it renders, a second task renews the lease every
//! third of it and asks four times a second whether the job still runs
//! (cancel reaches the render at its next tile). A rendered batch is
//! written back by a task of its own while the loop claims and renders
//! the next one (one write in flight at most: the next write waits for
//! it), so the render threads wait only for claims.
//!
//! PostgreSQL away: claims, renewals and write-backs are retried with
//! backoff (up to 5 s apart); a batch rendered meanwhile is written once
//! the database is back, as long as no one else claimed it (its lease
//! expired). Nothing is marked failed for it.

use super::{BatchStats, Claim, Claimed, Farm, Sizer};
use crate::render::{self, Observer, Scene};
use crate::scene::{BuildLimits, SceneSource};
use anyhow::Context;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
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
    /// Aim for batches of about this many seconds of this machine's
    /// rendering (the first batch of a job is 1 sample per pixel, to
    /// measure). Smaller: a new urgent job starts sooner and a killed
    /// worker loses less; larger: fewer claims and film uploads.
    #[arg(long, default_value_t = 2.0)]
    pub batch_s: f64,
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

/// Sizes batches from this worker's measured seconds per sample per pixel
/// of each job.
struct Measured<'a> {
    opts: &'a Options,
    per_spp: &'a HashMap<Uuid, f64>,
}

impl Sizer for Measured<'_> {
    fn size(&self, job: Uuid, samples_left: Option<u64>, seconds_left: Option<f64>) -> u32 {
        if let Some(n) = self.opts.batch_spp {
            return n;
        }
        let Some(&per) = self.per_spp.get(&job) else {
            return 1;
        };
        let mut secs = self.opts.batch_s;
        if let Some(left) = seconds_left {
            secs = secs.min(left.max(0.0));
        }
        let n = (secs / per.max(1e-9)).floor().clamp(1.0, u32::MAX as f64) as u32;
        samples_left.map_or(n, |l| n.min(l.min(u32::MAX as u64) as u32))
    }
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

/// Claims and renders batches until `stop` turns true; a batch being
/// rendered then is let go of (the next claimer takes it at once).
pub async fn work(
    farm: Farm,
    pool: Arc<rayon::ThreadPool>,
    opts: Arc<Options>,
    mut stop: watch::Receiver<bool>,
    tally: Arc<Tally>,
) {
    let mut scenes: HashMap<Uuid, Arc<Scene>> = HashMap::new();
    let mut per_spp: HashMap<Uuid, f64> = HashMap::new();
    let mut wait = Duration::from_millis(100);
    let mut away = false;
    let mut writing: Option<tokio::task::JoinHandle<()>> = None;
    while !*stop.borrow() {
        let t0 = Instant::now();
        let sizer = Measured {
            opts: &opts,
            per_spp: &per_spp,
        };
        match farm.claim(&opts.name, opts.lease, &sizer).await {
            Ok(got) => {
                if std::mem::take(&mut away) {
                    tracing::info!("the database is back");
                }
                wait = Duration::from_millis(100);
                match got {
                    Claimed::Batch(c) => {
                        Tally::add(&tally.claim_us, t0.elapsed());
                        let job = c.job;
                        if scenes.len() > 4 && !scenes.contains_key(&job) {
                            scenes.clear();
                            per_spp.clear();
                        }
                        match run_batch(&farm, &pool, &opts, &mut scenes, c, &mut stop, &tally)
                            .await
                        {
                            Some(done) => {
                                per_spp.insert(job, done.secs_per_spp);
                                // One write-back in flight at most: the
                                // next batch renders while this one goes.
                                if let Some(p) = writing.take() {
                                    let t1 = Instant::now();
                                    let _ = p.await;
                                    Tally::add(&tally.wait_us, t1.elapsed());
                                }
                                writing = Some(tokio::spawn(write_back(
                                    farm.clone(),
                                    done,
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

/// A rendered batch, to be written back.
struct Rendered {
    claim: Claim,
    sums: Vec<u8>,
    stats: BatchStats,
    /// Seconds per sample per pixel it took.
    secs_per_spp: f64,
}

/// Renders one claimed batch (None when the job cannot be rendered here or
/// the batch did not finish).
async fn run_batch(
    farm: &Farm,
    pool: &Arc<rayon::ThreadPool>,
    opts: &Options,
    scenes: &mut HashMap<Uuid, Arc<Scene>>,
    c: Claim,
    stop: &mut watch::Receiver<bool>,
    tally: &Tally,
) -> Option<Rendered> {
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
                match farm.should_go_on(&c).await {
                    Ok(false) => halt.store(true, Ordering::Relaxed),
                    Ok(true) => {}
                    Err(e) => tracing::debug!(error = %e, "cannot check the job"),
                }
            }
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
/// is away (unless the worker stops meanwhile).
async fn write_back(farm: Farm, r: Rendered, mut stop: watch::Receiver<bool>, tally: Arc<Tally>) {
    let c = &r.claim;
    let t0 = Instant::now();
    let mut wait = Duration::from_millis(100);
    let written = loop {
        match farm.complete(c, &r.sums, r.stats).await {
            Ok(w) => break w,
            Err(e) if *stop.borrow() => {
                tracing::warn!(error = %e, "stopping with a batch not written back; it will be rendered again");
                return;
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot write a batch back; retrying");
                backoff(&mut wait, &mut stop).await;
            }
        }
    };
    Tally::add(&tally.write_us, t0.elapsed());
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
