//! The HTTP service: `radiant serve`.
//!
//! - [`app`] builds the axum router over an [`AppState`] (tests call it with
//!   `tower::ServiceExt::oneshot`, no socket needed); `routes.rs` only
//!   merges each resource's own `router()`;
//! - [`start`] locks and opens the store, requeues jobs a crash left
//!   running and starts the workers;
//! - [`run`] is the `serve` subcommand: all of the above on a socket (with
//!   header and body timeouts and a connection cap), until SIGINT/SIGTERM.
//!
//! Where things are: `config.rs` the flags and limits; `state.rs` the
//! shared state and what handlers ask of it; `http.rs` the extractors and
//! response helpers; one file per resource (`jobs.rs`, `streams.rs`,
//! `reference.rs`, `comparisons.rs`, `assets.rs`, `share.rs`, `hub.rs`,
//! `ops.rs`, `dashboard.rs`); `worker.rs` the queue and the renders;
//! `store.rs` the job store (SQLite and files, or PostgreSQL); `farm/` one
//! job across many machines on PostgreSQL (batches, `radiant worker`);
//! `auth.rs`, `cors.rs`, `guard.rs` who may call.
//!
//! Rendering, scene parsing and image encoding never run on the async
//! threads: they run on blocking threads inside one shared rayon pool.

mod assets;
pub mod auth;
mod comparisons;
mod config;
pub mod cors;
mod dashboard;
mod error;
pub mod farm;
mod guard;
mod http;
mod hub;
mod jobs;
mod metrics;
mod model;
mod ops;
mod probe;
mod reference;
mod routes;
mod share;
mod state;
mod store;
mod streams;
mod submit;
mod worker;

pub use config::{Config, ConnLimits, Limits, ServeArgs};
pub use error::ApiError;
pub use farm::{run_worker, BatchArgs, WorkerArgs};
pub use model::{JobView, Status};
pub use probe::{healthcheck, HealthcheckArgs};
pub use routes::{app, ROUTES};
pub use state::AppState;

use anyhow::Context;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{watch, Notify, Semaphore};

/// Takes the data folder's lock: one server per folder. The lock is the
/// OS's (`flock`), held while the returned file is open, so a crash or
/// `kill -9` releases it; the file records the holder's process id for the
/// message a second server prints.
fn lock_data_dir(dir: &std::path::Path) -> anyhow::Result<std::fs::File> {
    use std::io::{Read, Seek, Write};
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the data folder {}", dir.display()))?;
    let path = dir.join("radiant.lock");
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("cannot open the lock file {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            anyhow::bail!(
                "the data folder {} is in use by another radiant server{}: one server per data folder (stop it, or give this one another --data-dir)",
                dir.display(),
                if holder.is_empty() {
                    String::new()
                } else {
                    format!(" (process {holder})")
                }
            );
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
    let _ = file.set_len(0);
    let _ = file.rewind();
    let _ = write!(file, "{}", std::process::id());
    let _ = file.flush();
    Ok(file)
}

/// Locks and opens the store (SQLite in `config.data_dir`, or PostgreSQL
/// at `config.database`), requeues jobs a crash left running (SQLite), and
/// starts the workers on the current tokio runtime: with PostgreSQL, the
/// farm's coordinator and (unless `config.render` is off) a worker loop of
/// the farm.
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
    let lock = lock_data_dir(&config.data_dir)?;
    let store = match &config.database {
        Some(url) => {
            store::Store::open_postgres(url, &config.data_dir, config.keep_results).await?
        }
        None => store::Store::open(&config.data_dir).await?,
    };
    let db_lock = match store.pg() {
        Some(p) => Some(farm::lock_server(p).await?),
        None => None,
    };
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
    let scenes = tokio::task::spawn_blocking(ops::bundled_scenes).await?;
    let parse_kib = (config.limits.max_parse_bytes / 1024).max(1);
    let inner = Arc::new(state::Inner {
        parse_budget: Semaphore::new(parse_kib),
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
        held_bytes: AtomicUsize::new(0),
        lock: Mutex::new(Some(lock)),
        db_lock: Mutex::new(db_lock),
    });
    let state = AppState(inner);
    // Unfinished jobs get their live entry so streams can follow them
    // (with SQLite only queued ones are left: recovery requeued the rest).
    for view in state.store.unfinished().await? {
        state.insert_live(worker::Live::new(view));
    }
    let mut workers = Vec::new();
    if let Some(pg) = state.store.pg().cloned() {
        workers.push(tokio::spawn(farm::coordinator::run(state.clone())));
        if state.config.render {
            let name = format!("server:{}", std::process::id());
            let opts = farm::worker::Options::new(
                name,
                &state.config.batches,
                state.config.build_limits(),
            );
            workers.push(tokio::spawn(farm::worker::work(
                farm::Farm::new(pg),
                state.pool.clone(),
                Arc::new(opts),
                state.shutdown_signal(),
                Arc::new(farm::worker::Tally::default()),
            )));
        }
    } else {
        for n in 0..state.config.concurrency {
            workers.push(tokio::spawn(worker::worker(state.clone(), n)));
        }
    }
    *state.workers.lock().unwrap_or_else(|e| e.into_inner()) = workers;
    Ok(state)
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

/// Keeps glibc's malloc to two arenas. Each thread that allocates may
/// otherwise get an arena of its own, and freed memory stays in them: after
/// three big inline meshes, 200 MB stayed resident with the default and
/// 43 MB with two arenas (together with [`worker::trim_heap`] after each
/// job). Call before any thread starts.
fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; no thread has
    // started yet.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
    }
}

/// Runs the server until SIGINT/SIGTERM.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    limit_malloc_arenas();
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
    // Open on loopback: only this machine's own names may be the Host, so
    // a web page cannot reach the server through a rebound DNS name.
    config.host_check = config.token.is_none() && addr.ip().is_loopback();
    let conn = config.conn.clone();
    let state = start(config).await?;
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("cannot listen on {addr}"))?;
    let local = listener.local_addr()?;
    tracing::info!(
        addr = %local,
        data_dir = %args.data_dir.display(),
        store = if state.store.is_farm() { "postgres" } else { "sqlite" },
        "radiant serving"
    );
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
    tokio::spawn(async move {
        signal().await;
        tracing::info!("shutting down");
        s2.begin_shutdown();
    });
    accept_loop(listener, app(state.clone()), &conn, state.shutdown_signal()).await;
    state.shutdown().await;
    tracing::info!("stopped");
    Ok(())
}

/// Serves connections until `stop` turns true: each connection's headers
/// must arrive within `conn.header_timeout` (hyper closes it otherwise),
/// and at most `conn.max_connections` are open at once (past that, new
/// ones wait in the listen backlog). Then in-flight requests get 5 s.
async fn accept_loop(
    listener: tokio::net::TcpListener,
    app: axum::Router,
    conn: &ConnLimits,
    mut stop: watch::Receiver<bool>,
) {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let open = Arc::new(Semaphore::new(conn.max_connections));
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(conn.header_timeout);
    loop {
        let permit = tokio::select! {
            p = open.clone().acquire_owned() => match p { Ok(p) => p, Err(_) => break },
            _ = stop.wait_for(|s| *s) => break,
        };
        let (stream, _peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(s) => s,
                Err(e) => {
                    // Out of file descriptors and the like: wait, go on.
                    tracing::warn!(error = %e, "cannot accept a connection");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = stop.wait_for(|s| *s) => break,
        };
        let _ = stream.set_nodelay(true);
        let service = hyper_util::service::TowerToHyperService::new(app.clone());
        let conn = builder.serve_connection(TokioIo::new(stream), service);
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(error = %e, "connection ended with an error");
            }
            drop(permit);
        });
    }
    // Streams end on the signal; give in-flight requests a moment.
    if tokio::time::timeout(Duration::from_secs(5), graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!("connections still open after 5 s; closing them");
    }
}
