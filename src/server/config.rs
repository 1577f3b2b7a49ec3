//! What `radiant serve` is told: its flags ([`ServeArgs`]), the limits of
//! what a request may ask for ([`Limits`]) and the resolved configuration
//! the server runs with ([`Config`]).

use super::auth;
use std::path::PathBuf;
use std::time::Duration;

/// Options of `radiant serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free port; the address is
    /// printed on stdout).
    #[arg(long, default_value = "127.0.0.1:8080", env = "RADIANT_ADDR")]
    pub addr: String,
    /// Where jobs and images are stored. One server at a time: the folder
    /// is locked while the server runs.
    #[arg(long, default_value = "data", env = "RADIANT_DATA_DIR")]
    pub data_dir: PathBuf,
    /// Keep jobs, batches and images in this PostgreSQL database instead of
    /// SQLite under --data-dir (which then holds only uploaded assets), so
    /// `radiant worker`s on other machines render its jobs too: e.g.
    /// postgres://radiant:secret@db:5432/radiant.
    #[arg(long, env = "RADIANT_DATABASE_URL", hide_env_values = true)]
    pub database: Option<String>,
    /// With --database: leave the rendering to the workers (this server
    /// only serves the API and merges their batches).
    #[arg(long, requires = "database")]
    pub no_render: bool,
    /// With --database: keep a finished job's merged film sums (its
    /// `results` row, f64, 48 bytes a pixel) instead of deleting them once
    /// its images are written: for checking a farm's render against a
    /// one-process one to the last bit.
    #[arg(long, requires = "database")]
    pub keep_results: bool,
    #[command(flatten)]
    pub batches: crate::server::BatchArgs,
    /// Jobs rendered at once (they share the worker threads).
    #[arg(long, default_value_t = 1)]
    pub concurrency: usize,
    /// Render threads [default: every core].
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
    /// Most bytes of scene JSON parsed at once; more requests wait their
    /// turn (it bounds the memory of concurrent big inline scenes).
    #[arg(long, default_value_t = Limits::default().max_parse_bytes)]
    pub max_parse_bytes: usize,
    /// Seconds a client has to send a request's headers; slower
    /// connections are closed.
    #[arg(long, default_value_t = 10.0)]
    pub header_timeout_s: f64,
    /// Seconds a client has to send a request's body (408 after).
    #[arg(long, default_value_t = 60.0)]
    pub body_timeout_s: f64,
    /// Most open client connections; past it new ones wait to be accepted.
    #[arg(long, default_value_t = 512)]
    pub max_connections: usize,
    /// An origin whose pages may call the API from a browser (CORS), like
    /// `https://dash.example.com`; repeatable; `*` allows any [default:
    /// none]. Other origins' pages cannot change anything (POST, PUT,
    /// DELETE are refused with 403).
    #[arg(
        long = "cors-origin",
        value_name = "ORIGIN",
        env = "RADIANT_CORS_ORIGINS",
        value_delimiter = ','
    )]
    pub cors_origins: Vec<String>,
    /// A host name clients may use besides loopback names and addresses,
    /// when the server listens on loopback without tokens (where every
    /// other `Host` is refused, against DNS rebinding); repeatable.
    #[arg(
        long = "allowed-host",
        value_name = "HOST",
        env = "RADIANT_ALLOWED_HOSTS",
        value_delimiter = ','
    )]
    pub allowed_hosts: Vec<String>,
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
    /// Bytes of scene JSON being parsed at once (a semaphore).
    pub max_parse_bytes: usize,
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
            max_parse_bytes: 32 << 20,
        }
    }
}

/// How connections are read: timeouts and a cap (against slow clients).
#[derive(Debug, Clone)]
pub struct ConnLimits {
    pub header_timeout: Duration,
    pub body_timeout: Duration,
    pub max_connections: usize,
}

impl Default for ConnLimits {
    fn default() -> Self {
        ConnLimits {
            header_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(60),
            max_connections: 512,
        }
    }
}

/// The server's configuration.
#[derive(Debug, Clone)]
pub struct Config {
    pub data_dir: PathBuf,
    /// A PostgreSQL URL: the farm's store instead of SQLite.
    pub database: Option<String>,
    /// With a database: whether this server renders batches too.
    pub render: bool,
    /// With a database: keep finished jobs' `results` rows.
    pub keep_results: bool,
    /// How the farm cuts and leases batches.
    pub batches: crate::server::BatchArgs,
    /// Jobs rendered at once; 0 starts no workers (jobs only queue: for
    /// tests of the queue itself).
    pub concurrency: usize,
    /// Render threads; None for every core.
    pub threads: Option<usize>,
    pub frame_interval: Duration,
    pub limits: Limits,
    pub conn: ConnLimits,
    /// The access token; None: no tokens (every route open).
    pub token: Option<String>,
    /// Origins allowed to call the API from a browser (`*` for any).
    pub cors_origins: Vec<String>,
    /// Refuse requests whose `Host` is not a loopback name or address (or
    /// one of `allowed_hosts`): on for a loopback server without tokens,
    /// where DNS rebinding would otherwise let any web page in.
    pub host_check: bool,
    pub allowed_hosts: Vec<String>,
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
            database: None,
            render: true,
            keep_results: false,
            batches: Default::default(),
            concurrency: 1,
            threads: None,
            frame_interval: Duration::from_millis(500),
            limits: Limits::default(),
            conn: ConnLimits::default(),
            token: None,
            cors_origins: Vec::new(),
            host_check: false,
            allowed_hosts: Vec::new(),
        }
    }
}

fn seconds(s: f64) -> Duration {
    Duration::from_secs_f64(if s.is_finite() {
        s.clamp(0.05, 86_400.0)
    } else {
        86_400.0
    })
}

impl From<&ServeArgs> for Config {
    fn from(a: &ServeArgs) -> Self {
        Config {
            data_dir: a.data_dir.clone(),
            database: a.database.clone(),
            render: !a.no_render,
            keep_results: a.keep_results,
            batches: a.batches.clone(),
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
                max_parse_bytes: a.max_parse_bytes.max(1),
            },
            conn: ConnLimits {
                header_timeout: seconds(a.header_timeout_s),
                body_timeout: seconds(a.body_timeout_s),
                max_connections: a.max_connections.max(1),
            },
            // Resolved by `serve` (it may generate one).
            token: a.token.clone(),
            cors_origins: a.cors_origins.clone(),
            // Set by `serve` once it knows the address and the token.
            host_check: false,
            allowed_hosts: a.allowed_hosts.clone(),
        }
    }
}
