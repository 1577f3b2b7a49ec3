//! The HTTP service: `radiant serve`.
//!
//! - [`app`] builds the axum router over an [`AppState`] (tests call it with
//!   `tower::ServiceExt::oneshot`, no socket needed);
//! - [`start`] opens the store, requeues jobs a crash left running and starts
//!   the workers;
//! - [`run`] is the `serve` subcommand: all of the above on a socket, until
//!   SIGINT/SIGTERM.
//!
//! Rendering, scene parsing and image encoding never run on the async
//! threads: they run on blocking threads inside one shared rayon pool.

mod assets;
pub mod auth;
mod comparisons;
pub mod cors;
mod dashboard;
mod error;
mod hub;
mod jobs;
mod metrics;
mod model;
mod probe;
mod reference;
mod routes;
mod store;
mod streams;
mod submit;

pub use probe::{healthcheck, HealthcheckArgs};

pub use error::ApiError;
pub use model::{JobView, Status};
pub use routes::{app, ROUTES};

use anyhow::Context;
use std::collections::HashMap;
use std::future::IntoFuture;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{watch, Notify};
use uuid::Uuid;

/// Options of `radiant serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free port; the address is
    /// printed on stdout).
    #[arg(long, default_value = "127.0.0.1:8080", env = "RADIANT_ADDR")]
    pub addr: String,
    /// Where jobs and images are stored.
    #[arg(long, default_value = "data", env = "RADIANT_DATA_DIR")]
    pub data_dir: PathBuf,
    /// Jobs rendered at once (they share the worker threads).
    #[arg(long, default_value_t = 1)]
    pub concurrency: usize,
    /// Render threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Publish a progressive frame at most this often, in milliseconds.
    #[arg(long, default_value_t = 500)]
    pub frame_interval_ms: u64,
    /// Largest request body, in bytes.
    #[arg(long, default_value_t = Limits::default().max_body_bytes)]
    pub max_body_bytes: usize,
    /// Largest width or height of an image.
    #[arg(long, default_value_t = Limits::default().max_dimension)]
    pub max_dimension: u32,
    /// Most pixels in an image.
    #[arg(long, default_value_t = Limits::default().max_pixels)]
    pub max_pixels: u64,
    /// Most samples per pixel of a job.
    #[arg(long, default_value_t = Limits::default().max_spp)]
    pub max_spp: u32,
    /// Longest time_limit_s of a job.
    #[arg(long, default_value_t = Limits::default().max_time_limit_s)]
    pub max_time_limit_s: f64,
    /// Most triangles in a scene.
    #[arg(long, default_value_t = Limits::default().max_triangles)]
    pub max_triangles: usize,
    /// Largest uploaded asset file (PUT /v1/assets/...), in bytes.
    #[arg(long, default_value_t = Limits::default().max_asset_bytes)]
    pub max_asset_bytes: usize,
    /// Most jobs waiting in the queue; more are refused with 429.
    #[arg(long, default_value_t = Limits::default().max_queue)]
    pub max_queue: usize,
    /// An origin whose pages may call the API from a browser (CORS), like
    /// `https://dash.example.com`; repeatable; `*` allows any. Default: none.
    #[arg(
        long = "cors-origin",
        value_name = "ORIGIN",
        env = "RADIANT_CORS_ORIGINS",
        value_delimiter = ','
    )]
    pub cors_origins: Vec<String>,
    /// When requests need an access token: `auto` is on when a token is
    /// configured or the address is not a loopback one.
    #[arg(long, value_enum, default_value = "auto", env = "RADIANT_AUTH")]
    pub auth: auth::AuthMode,
    /// The access token (clients send `Authorization: Bearer TOKEN`; at
    /// least 16 characters). When tokens are on and none is given, one is
    /// generated and printed once on stdout.
    #[arg(long, env = "RADIANT_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Read the access token from this file (e.g. a Docker secret).
    #[arg(long, env = "RADIANT_TOKEN_FILE", conflicts_with = "token")]
    pub token_file: Option<PathBuf>,
}

/// What a request may ask for.
#[derive(Debug, Clone)]
pub struct Limits {
    pub max_body_bytes: usize,
    pub max_dimension: u32,
    pub max_pixels: u64,
    pub max_spp: u32,
    pub max_time_limit_s: f64,
    pub max_triangles: usize,
    pub max_queue: usize,
    pub max_asset_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_body_bytes: 16 << 20,
            max_dimension: 8192,
            max_pixels: 4096 * 4096,
            max_spp: 1 << 16,
            max_time_limit_s: 24.0 * 3600.0,
            max_triangles: 5_000_000,
            max_queue: 1000,
            max_asset_bytes: 64 << 20,
        }
    }
}

/// The server's configuration.
#[derive(Debug, Clone)]
pub struct Config {
    pub data_dir: PathBuf,
    /// Jobs rendered at once; 0 starts no workers (jobs only queue: for
    /// tests of the queue itself).
    pub concurrency: usize,
    /// Render threads; None for every core.
    pub threads: Option<usize>,
    pub frame_interval: Duration,
    pub limits: Limits,
    /// The access token; None: no tokens (every route open).
    pub token: Option<String>,
    /// Origins allowed to call the API from a browser (`*` for any).
    pub cors_origins: Vec<String>,
}

impl Config {
    /// The folder uploaded assets (glTF files, their buffers and images)
    /// live in; scenes' `gltf` shapes are resolved in it.
    pub fn asset_dir(&self) -> PathBuf {
        self.data_dir.join("assets")
    }

    /// What a scene is built with on this server.
    pub fn build_limits(&self) -> crate::scene::BuildLimits {
        crate::scene::BuildLimits {
            max_triangles: self.limits.max_triangles,
            asset_root: Some(crate::scene::AssetRoot::new(self.asset_dir())),
        }
    }

    pub fn new(data_dir: impl Into<PathBuf>) -> Self {
        Config {
            data_dir: data_dir.into(),
            concurrency: 1,
            threads: None,
            frame_interval: Duration::from_millis(500),
            limits: Limits::default(),
            token: None,
            cors_origins: Vec::new(),
        }
    }
}

impl From<&ServeArgs> for Config {
    fn from(a: &ServeArgs) -> Self {
        Config {
            data_dir: a.data_dir.clone(),
            concurrency: a.concurrency.max(1),
            threads: a.threads,
            frame_interval: Duration::from_millis(a.frame_interval_ms.max(10)),
            limits: Limits {
                max_body_bytes: a.max_body_bytes,
                max_dimension: a.max_dimension,
                max_pixels: a.max_pixels,
                max_spp: a.max_spp,
                max_time_limit_s: a.max_time_limit_s,
                max_triangles: a.max_triangles,
                max_queue: a.max_queue,
                max_asset_bytes: a.max_asset_bytes,
            },
            // Resolved by `serve` (it may generate one).
            token: a.token.clone(),
            cors_origins: a.cors_origins.clone(),
        }
    }
}

/// Shared by every handler and worker.
pub struct Inner {
    pub config: Config,
    store: store::Store,
    live: Mutex<HashMap<Uuid, Arc<jobs::Live>>>,
    wake: Notify,
    shutdown: watch::Sender<bool>,
    /// Mirrors `shutdown` for the render threads (checked per tile).
    stopping: AtomicBool,
    pool: Arc<rayon::ThreadPool>,
    metrics: metrics::Metrics,
    workers: Mutex<Vec<tokio::task::JoinHandle<()>>>,
    scenes: serde_json::Value,
    auth: auth::Auth,
    cors: cors::Policy,
    /// Every live job's changes, for `GET /v1/events`.
    hub: tokio::sync::broadcast::Sender<hub::Note>,
}

/// A handle on the running server.
#[derive(Clone)]
pub struct AppState(Arc<Inner>);

impl std::ops::Deref for AppState {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

/// Opens the store in `config.data_dir`, requeues jobs left running, and
/// starts the workers on the current tokio runtime.
pub async fn start(config: Config) -> anyhow::Result<AppState> {
    if let Some(t) = &config.token {
        if t.chars().count() < auth::MIN_TOKEN_LEN || t.trim() != t {
            anyhow::bail!(
                "the access token must be at least {} characters, without surrounding spaces",
                auth::MIN_TOKEN_LEN
            );
        }
    }
    let auth = auth::Auth::new(config.token.as_deref())?;
    let cors = cors::Policy::parse(&config.cors_origins)?;
    let store = store::Store::open(&config.data_dir).await?;
    let asset_dir = config.asset_dir();
    tokio::fs::create_dir_all(&asset_dir)
        .await
        .with_context(|| format!("cannot create the asset folder {}", asset_dir.display()))?;
    let requeued = store.recover().await.context("cannot recover jobs")?;
    if requeued > 0 {
        tracing::info!(
            requeued,
            "jobs left running by the last run are queued again"
        );
    }
    let mut builder = rayon::ThreadPoolBuilder::new().thread_name(|i| format!("render-{i}"));
    if let Some(n) = config.threads {
        builder = builder.num_threads(n);
    }
    let pool = Arc::new(builder.build().context("cannot start the render threads")?);
    let scenes = tokio::task::spawn_blocking(routes::bundled_scenes).await?;
    let inner = Arc::new(Inner {
        config,
        store,
        live: Mutex::new(HashMap::new()),
        wake: Notify::new(),
        shutdown: watch::Sender::new(false),
        stopping: AtomicBool::new(false),
        pool,
        metrics: metrics::Metrics::default(),
        workers: Mutex::new(Vec::new()),
        scenes,
        auth,
        cors,
        hub: tokio::sync::broadcast::Sender::new(hub::CAPACITY),
    });
    let state = AppState(inner);
    // Queued jobs get their live entry so streams can follow them.
    for view in state.store.queued().await? {
        state.insert_live(jobs::Live::new(view));
    }
    let mut workers = Vec::new();
    for n in 0..state.config.concurrency {
        workers.push(tokio::spawn(jobs::worker(state.clone(), n)));
    }
    *state.workers.lock().unwrap_or_else(|e| e.into_inner()) = workers;
    Ok(state)
}

impl AppState {
    fn live(&self, id: Uuid) -> Option<Arc<jobs::Live>> {
        self.live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&id)
            .cloned()
    }

    fn insert_live(&self, live: Arc<jobs::Live>) {
        hub::follow(self.hub.clone(), &live);
        self.live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(live.id, live);
    }

    fn remove_live(&self, id: Uuid) {
        self.live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&id);
    }

    /// The live entry of a claimed job (made from the store if missing).
    async fn live_or_load(&self, id: Uuid) -> anyhow::Result<Arc<jobs::Live>> {
        if let Some(l) = self.live(id) {
            return Ok(l);
        }
        let view = self
            .store
            .get(id)
            .await?
            .context("claimed job is not in the store")?;
        let live = jobs::Live::new(view);
        self.insert_live(live.clone());
        Ok(live)
    }

    /// Whether requests need an access token.
    pub fn auth_is_on(&self) -> bool {
        self.auth.is_on()
    }

    /// A read-only share token for `resource`, valid until `expires` (Unix
    /// seconds): what `POST /v1/jobs/{id}/share` hands out.
    pub fn share_token(&self, resource: auth::Resource, expires: u64) -> String {
        self.auth.sign(resource, expires)
    }

    /// True once shutdown has begun.
    pub fn is_stopping(&self) -> bool {
        self.stopping.load(Ordering::Relaxed)
    }

    /// Stops taking jobs, cancels running renders (they are requeued), ends
    /// open streams, and waits for the workers; then closes the store.
    pub async fn shutdown(&self) {
        self.begin_shutdown();
        let workers = std::mem::take(&mut *self.workers.lock().unwrap_or_else(|e| e.into_inner()));
        for w in workers {
            if tokio::time::timeout(Duration::from_secs(10), w)
                .await
                .is_err()
            {
                tracing::warn!("a worker did not stop in time");
            }
        }
        self.store.close().await;
    }

    /// A receiver that turns true when shutdown begins (for a server loop
    /// started outside [`run`], e.g. in tests).
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }

    /// Signals everything to stop (streams end, renders cancel).
    pub fn begin_shutdown(&self) {
        self.stopping.store(true, Ordering::Relaxed);
        self.shutdown.send_replace(true);
    }
}

async fn signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!(error = %e, "cannot listen for SIGTERM");
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

/// Runs the server until SIGINT/SIGTERM.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "radiant=info,tower_http=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(serve(args))
}

/// Settles the access token of `serve`: from --token, --token-file or
/// generated (returned, to be printed once), or none when tokens are off.
fn resolve_token(
    args: &ServeArgs,
    addr: &SocketAddr,
    config: &mut Config,
) -> anyhow::Result<Option<String>> {
    let configured = match &args.token_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the token file {}", p.display()))?;
            Some(text.trim().to_string())
        }
        None => args.token.clone(),
    };
    let on = match args.auth {
        auth::AuthMode::On => true,
        auth::AuthMode::Off => false,
        auth::AuthMode::Auto => configured.is_some() || !addr.ip().is_loopback(),
    };
    if !on {
        config.token = None;
        return Ok(None);
    }
    match configured {
        Some(t) => {
            config.token = Some(t);
            Ok(None)
        }
        None => {
            let t = auth::generate_token()?;
            config.token = Some(t.clone());
            Ok(Some(t))
        }
    }
}

async fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let addr: SocketAddr = args.addr.parse().with_context(|| {
        format!(
            "--addr {:?} is not an address like 127.0.0.1:8080",
            args.addr
        )
    })?;
    let mut config = Config::from(&args);
    let generated = resolve_token(&args, &addr, &mut config)?;
    let state = start(config).await?;
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("cannot listen on {addr}"))?;
    let local = listener.local_addr()?;
    tracing::info!(addr = %local, data_dir = %args.data_dir.display(), "radiant serving");
    {
        use std::io::Write;
        let mut out = std::io::stdout();
        let _ = writeln!(out, "radiant: listening on http://{local}");
        if let Some(t) = &generated {
            let _ = writeln!(
                out,
                "radiant: access token (generated for this run; clients send \"Authorization: Bearer TOKEN\"): {t}"
            );
        }
        let _ = out.flush();
    }
    if state.auth_is_on() {
        tracing::info!("access tokens are on");
    } else if !addr.ip().is_loopback() {
        tracing::warn!(%addr, "access tokens are off (--auth off) on a non-loopback address: anyone who can reach it can submit and cancel jobs");
    }
    let s2 = state.clone();
    let server = axum::serve(listener, app(state.clone())).with_graceful_shutdown(async move {
        signal().await;
        tracing::info!("shutting down");
        s2.begin_shutdown();
    });
    let mut server = std::pin::pin!(server.into_future());
    let mut stop = state.shutdown.subscribe();
    tokio::select! {
        r = &mut server => r.context("server error")?,
        _ = stop.wait_for(|s| *s) => {
            // Streams end on the signal; give in-flight requests a moment.
            match tokio::time::timeout(Duration::from_secs(5), &mut server).await {
                Ok(r) => r.context("server error")?,
                Err(_) => tracing::warn!("connections still open after 5 s; closing them"),
            }
        }
    }
    state.shutdown().await;
    tracing::info!("stopped");
    Ok(())
}
