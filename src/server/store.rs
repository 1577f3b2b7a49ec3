//! The durable store, with two backends behind one interface:
//!
//! - SQLite (the embedded default): jobs in `radiant.db` under the data
//!   folder, images and reports as files beside it;
//! - PostgreSQL (`--database postgres://…`): jobs, the farm's batches and
//!   results, images, reports and uploaded references all in the database,
//!   so any number of workers on any number of machines share them.
//!
//! The queries are the same sqlx code for both (written with `$1`
//! placeholders, which sqlx's SQLite driver takes too, and types both
//! decode alike). What differs is here and only here: the schema and its
//! migration ([`SQLITE_SCHEMA`], [`POSTGRES_SCHEMA`]), where a file lives
//! ([`Store::put_file`]), what recovery does after a crash
//! ([`Store::recover`]), and the end of a job (PostgreSQL drops its
//! batches in the same transaction). The farm's own queries (`SKIP
//! LOCKED` claims, leases) are PostgreSQL's alone: `farm/`.
//!
//! Every state change is one statement (or one transaction), so a crash
//! (even `kill -9`) leaves each job in exactly one state.

use super::model::{rfc3339, ErrorView, JobFailure, JobView, Links, ProgressView, Status};
use super::reference::ReferenceSpec;
use crate::render::Settings;
use anyhow::Context;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::SqlitePool;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;
use uuid::Uuid;

const SQLITE_SCHEMA: &str = r#"
CREATE TABLE IF NOT EXISTS jobs (
    seq            INTEGER PRIMARY KEY AUTOINCREMENT,
    id             TEXT NOT NULL UNIQUE,
    status         TEXT NOT NULL,
    priority       INTEGER NOT NULL DEFAULT 0,
    scene          TEXT NOT NULL,
    scene_name     TEXT,
    settings       TEXT NOT NULL,
    width          INTEGER NOT NULL,
    height         INTEGER NOT NULL,
    created_at     INTEGER NOT NULL,
    started_at     INTEGER,
    finished_at    INTEGER,
    progress       TEXT,
    error_estimate TEXT,
    warnings       TEXT NOT NULL DEFAULT '[]',
    error          TEXT,
    frames         INTEGER NOT NULL DEFAULT 0,
    attempts       INTEGER NOT NULL DEFAULT 0,
    has_image      INTEGER NOT NULL DEFAULT 0,
    reference      TEXT,
    depends_on     TEXT,
    spp_target     INTEGER,
    time_limit_ms  INTEGER
);
CREATE INDEX IF NOT EXISTS jobs_queue ON jobs (status, priority DESC, seq);
CREATE TABLE IF NOT EXISTS health (
    id INTEGER PRIMARY KEY,
    at INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS comparisons (
    id         TEXT PRIMARY KEY,
    created_at INTEGER NOT NULL,
    body       TEXT NOT NULL
);
"#;

/// Columns added after the first release, for SQLite stores made before
/// them.
const ADDED_COLUMNS: &[(&str, &str)] = &[
    ("reference", "TEXT"),
    ("depends_on", "TEXT"),
    ("spp_target", "INTEGER"),
    ("time_limit_ms", "INTEGER"),
];

/// The same tables in PostgreSQL (64-bit integers where SQLite's INTEGER
/// is, BOOLEAN for flags), and the farm's: `batches` (a range of sample
/// indices of a job, claimed under a lease, with its film sums once done),
/// `results` (a running job's merged film sums, checkpointed: what its
/// images are made from; deleted when it ends unless `--keep-results`),
/// `files` (images, reports, uploaded references). `radiant_now_ms()` is
/// the database's clock: leases and time limits are measured on one clock
/// whatever the machines' say.
const POSTGRES_SCHEMA: &str = r#"
CREATE TABLE IF NOT EXISTS jobs (
    seq              BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id               TEXT NOT NULL UNIQUE,
    status           TEXT NOT NULL,
    priority         INTEGER NOT NULL DEFAULT 0,
    scene            TEXT NOT NULL,
    scene_name       TEXT,
    settings         TEXT NOT NULL,
    width            BIGINT NOT NULL,
    height           BIGINT NOT NULL,
    created_at       BIGINT NOT NULL,
    started_at       BIGINT,
    finished_at      BIGINT,
    progress         TEXT,
    error_estimate   TEXT,
    warnings         TEXT NOT NULL DEFAULT '[]',
    error            TEXT,
    frames           BIGINT NOT NULL DEFAULT 0,
    attempts         BIGINT NOT NULL DEFAULT 0,
    has_image        BOOLEAN NOT NULL DEFAULT false,
    reference        TEXT,
    depends_on       TEXT,
    spp_target       BIGINT,
    time_limit_ms    BIGINT,
    next_sample      BIGINT NOT NULL DEFAULT 0,
    cancel_requested BOOLEAN NOT NULL DEFAULT false,
    failure          TEXT
);
CREATE INDEX IF NOT EXISTS jobs_queue ON jobs (status, priority DESC, seq);
CREATE TABLE IF NOT EXISTS health (
    id BIGINT PRIMARY KEY,
    at BIGINT NOT NULL
);
CREATE TABLE IF NOT EXISTS comparisons (
    id         TEXT PRIMARY KEY,
    created_at BIGINT NOT NULL,
    body       TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS files (
    key        TEXT PRIMARY KEY,
    bytes      BYTEA NOT NULL,
    updated_at BIGINT NOT NULL
);
CREATE TABLE IF NOT EXISTS batches (
    id          BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    first       BIGINT NOT NULL,
    count       BIGINT NOT NULL,
    status      TEXT NOT NULL,
    token       TEXT,
    worker      TEXT,
    lease_until BIGINT,
    claims      BIGINT NOT NULL DEFAULT 0,
    sums        BYTEA,
    rays        BIGINT NOT NULL DEFAULT 0,
    shadow_rays BIGINT NOT NULL DEFAULT 0,
    nan         BIGINT NOT NULL DEFAULT 0,
    render_ms   BIGINT NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS batches_by_job ON batches (job_id, status);
CREATE INDEX IF NOT EXISTS batches_by_lease ON batches (status, lease_until);
CREATE TABLE IF NOT EXISTS results (
    job_id      TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    samples     BIGINT NOT NULL,
    batches     BIGINT NOT NULL,
    rays        BIGINT NOT NULL,
    shadow_rays BIGINT NOT NULL,
    nan         BIGINT NOT NULL,
    render_ms   BIGINT NOT NULL,
    reclaims    BIGINT NOT NULL DEFAULT 0,
    sums        BYTEA NOT NULL
);
-- Film sums are f64 noise to a compressor and images are compressed
-- already: stored out of line as they are, not run through pglz (which
-- cost more than the rest of a batch's write-back and merge together).
ALTER TABLE batches ALTER COLUMN sums SET STORAGE EXTERNAL;
ALTER TABLE results ALTER COLUMN sums SET STORAGE EXTERNAL;
ALTER TABLE files ALTER COLUMN bytes SET STORAGE EXTERNAL;
CREATE OR REPLACE FUNCTION radiant_now_ms() RETURNS BIGINT
    LANGUAGE sql VOLATILE AS $$ SELECT (extract(epoch FROM clock_timestamp()) * 1000)::BIGINT $$;
-- A job that stops rendering (a cancel asked for, a failure, its end) is
-- announced on the channel `radiant_job_stop` (payload: its id) when the
-- change commits: workers rendering it stop at once instead of at their
-- next poll.
CREATE OR REPLACE FUNCTION radiant_job_stopped() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    PERFORM pg_notify('radiant_job_stop', NEW.id);
    RETURN NULL;
END $$;
CREATE OR REPLACE TRIGGER radiant_job_stopped AFTER UPDATE ON jobs FOR EACH ROW
    WHEN ((NEW.cancel_requested AND NOT OLD.cancel_requested)
        OR (NEW.failure IS NOT NULL AND OLD.failure IS NULL)
        OR (NEW.status IS DISTINCT FROM OLD.status AND NEW.status NOT IN ('queued', 'running')))
    EXECUTE FUNCTION radiant_job_stopped();
"#;

/// The advisory lock that serializes schema creation (workers and the
/// server may start at once).
const SCHEMA_LOCK: i64 = 0x7261_6469_616e_7401;

/// The pool of whichever backend the store is.
#[derive(Clone)]
pub enum Db {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Runs `$body` with `$p` bound to the store's pool: the same sqlx code,
/// compiled once for each backend.
macro_rules! each_db {
    ($store:expr, $p:ident => $body:expr) => {
        match &$store.db {
            Db::Sqlite($p) => $body,
            Db::Postgres($p) => $body,
        }
    };
}

/// A job's row as the API reads it (both backends decode it alike).
#[derive(sqlx::FromRow)]
struct JobRow {
    id: String,
    status: String,
    priority: i32,
    scene_name: Option<String>,
    settings: String,
    width: i64,
    height: i64,
    created_at: i64,
    started_at: Option<i64>,
    finished_at: Option<i64>,
    progress: Option<String>,
    error_estimate: Option<String>,
    warnings: String,
    error: Option<String>,
    frames: i64,
    attempts: i64,
    has_image: bool,
    reference: Option<String>,
}

/// Connects to PostgreSQL at `url`, retrying with backoff while it is not
/// there yet (a farm's processes may start before the database), up to
/// `patience`.
pub async fn connect_postgres(
    url: &str,
    max_connections: u32,
    patience: Duration,
) -> anyhow::Result<PgPool> {
    let options = PgConnectOptions::from_str(url)
        .context(
            "--database is not a PostgreSQL URL like postgres://user:password@host:5432/radiant",
        )?
        .application_name("radiant");
    let pool = PgPoolOptions::new()
        .max_connections(max_connections)
        .acquire_timeout(Duration::from_secs(5))
        .connect_lazy_with(options);
    let started = std::time::Instant::now();
    let mut wait = Duration::from_millis(100);
    loop {
        match create_postgres_schema(&pool).await {
            Ok(()) => return Ok(pool),
            Err(e) if started.elapsed() < patience => {
                tracing::warn!(
                    error = format!("{e:#}"),
                    "PostgreSQL is not reachable yet; retrying"
                );
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(5));
            }
            Err(e) => return Err(e.context("cannot reach PostgreSQL")),
        }
    }
}

async fn create_postgres_schema(pool: &PgPool) -> anyhow::Result<()> {
    let mut tx = pool.begin().await?;
    sqlx::query("SELECT pg_advisory_xact_lock($1)")
        .bind(SCHEMA_LOCK)
        .execute(&mut *tx)
        .await?;
    sqlx::raw_sql(POSTGRES_SCHEMA)
        .execute(&mut *tx)
        .await
        .context("cannot create the job tables")?;
    tx.commit().await?;
    Ok(())
}

#[derive(Clone)]
pub struct Store {
    db: Db,
    /// The data folder: SQLite's database and files (PostgreSQL keeps its
    /// files in the database).
    dir: PathBuf,
    /// PostgreSQL: keep a finished job's `results` row (its merged f64
    /// film) instead of deleting it with the job's end.
    keep_results: bool,
}

/// A job as first stored.
pub struct NewJob {
    pub id: Uuid,
    pub priority: i32,
    /// The request's `scene` as JSON text: a bundled name or the inline
    /// object.
    pub scene: String,
    pub scene_name: Option<String>,
    pub settings: Settings,
    pub resolution: [u32; 2],
    pub created_at: i64,
    pub reference: Option<ReferenceSpec>,
}

/// A claimed job: what a worker needs to run it.
pub struct Claimed {
    pub id: Uuid,
    /// The request's `scene`, as JSON text.
    pub scene: String,
    pub settings: Settings,
    pub reference: Option<ReferenceSpec>,
}

/// Where a run ended.
pub struct Finish<'a> {
    pub status: Status,
    pub progress: &'a ProgressView,
    pub error_estimate: Option<ErrorView>,
    pub warnings: &'a [String],
    pub error: Option<&'a JobFailure>,
    pub frames: u64,
    pub has_image: bool,
    pub at: i64,
}

const COLUMNS: &str = "id, status, priority, scene_name, settings, width, height, created_at, \
     started_at, finished_at, progress, error_estimate, warnings, error, frames, attempts, has_image, \
     reference";

impl Store {
    /// Opens (creating if needed) the SQLite store in `dir`.
    pub async fn open(dir: &Path) -> anyhow::Result<Store> {
        for sub in ["jobs", "references"] {
            std::fs::create_dir_all(dir.join(sub))
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        let options = SqliteConnectOptions::new()
            .filename(dir.join("radiant.db"))
            .create_if_missing(true)
            // WAL + NORMAL: a committed transaction survives a process
            // crash; only a power loss can drop the last ones.
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options)
            .await
            .context("cannot open the job database")?;
        sqlx::raw_sql(SQLITE_SCHEMA)
            .execute(&pool)
            .await
            .context("cannot create the job tables")?;
        let have: Vec<String> = sqlx::query_scalar("SELECT name FROM pragma_table_info('jobs')")
            .fetch_all(&pool)
            .await
            .context("cannot read the job table's columns")?;
        for (name, ty) in ADDED_COLUMNS {
            if !have.iter().any(|h| h == name) {
                sqlx::raw_sql(&format!("ALTER TABLE jobs ADD COLUMN {name} {ty}"))
                    .execute(&pool)
                    .await
                    .with_context(|| format!("cannot add the column {name} to the job table"))?;
            }
        }
        Ok(Store {
            db: Db::Sqlite(pool),
            dir: dir.to_path_buf(),
            keep_results: false,
        })
    }

    /// Opens the PostgreSQL store at `url` (creating its tables if
    /// needed); `dir` is the local folder (uploaded assets).
    pub async fn open_postgres(url: &str, dir: &Path, keep_results: bool) -> anyhow::Result<Store> {
        let pool = connect_postgres(url, 16, Duration::from_secs(60)).await?;
        Ok(Store {
            db: Db::Postgres(pool),
            dir: dir.to_path_buf(),
            keep_results,
        })
    }

    /// Whether finished jobs keep their `results` row (PostgreSQL).
    pub fn keeps_results(&self) -> bool {
        self.keep_results
    }

    /// The PostgreSQL pool, when the store is PostgreSQL (the farm).
    pub fn pg(&self) -> Option<&PgPool> {
        match &self.db {
            Db::Postgres(p) => Some(p),
            Db::Sqlite(_) => None,
        }
    }

    /// Whether the store is PostgreSQL: jobs are cut into batches that
    /// workers anywhere claim, instead of rendered whole in this process.
    pub fn is_farm(&self) -> bool {
        self.pg().is_some()
    }

    /// One small real write (a row of its own), so a full or read-only
    /// database shows as an error: for `/healthz`.
    pub async fn probe_write(&self) -> anyhow::Result<()> {
        each_db!(self, p => {
            sqlx::query(
                "INSERT INTO health (id, at) VALUES (1, $1) ON CONFLICT (id) DO UPDATE SET at = excluded.at",
            )
            .bind(super::model::now_ms())
            .execute(p)
            .await?;
        });
        Ok(())
    }

    pub async fn close(&self) {
        each_db!(self, p => p.close().await)
    }

    /// The folder of a job's images (SQLite).
    pub fn job_dir(&self, id: Uuid) -> PathBuf {
        self.dir.join("jobs").join(id.to_string())
    }

    /// Writes a file of the store whole or not at all: `key` is a relative
    /// path like `jobs/<id>/image.png`. SQLite's store keeps it under the
    /// data folder (temp file, fsync, rename); PostgreSQL's in `files`.
    pub async fn put_file(&self, key: &str, bytes: Vec<u8>) -> anyhow::Result<()> {
        match &self.db {
            Db::Sqlite(_) => {
                let path = self.dir.join(key);
                tokio::task::spawn_blocking(move || -> anyhow::Result<()> {
                    if let Some(parent) = path.parent() {
                        std::fs::create_dir_all(parent)?;
                    }
                    super::worker::write_durable(&path, &bytes)?;
                    Ok(())
                })
                .await?
            }
            Db::Postgres(p) => {
                sqlx::query(
                    "INSERT INTO files (key, bytes, updated_at) VALUES ($1, $2, $3) \
                     ON CONFLICT (key) DO UPDATE SET bytes = excluded.bytes, updated_at = excluded.updated_at",
                )
                .bind(key)
                .bind(bytes)
                .bind(super::model::now_ms())
                .execute(p)
                .await?;
                Ok(())
            }
        }
    }

    /// A file of the store, or None when there is none under `key`.
    pub async fn get_file(&self, key: &str) -> anyhow::Result<Option<Vec<u8>>> {
        match &self.db {
            Db::Sqlite(_) => match tokio::fs::read(self.dir.join(key)).await {
                Ok(b) => Ok(Some(b)),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                Err(e) => Err(e.into()),
            },
            Db::Postgres(p) => Ok(sqlx::query_scalar("SELECT bytes FROM files WHERE key = $1")
                .bind(key)
                .fetch_optional(p)
                .await?),
        }
    }

    /// After a crash. SQLite (one process renders): jobs left running go
    /// back to the queue, from scratch. PostgreSQL (a farm): nothing to do,
    /// running jobs go on (their merged batches are in `results`, workers
    /// elsewhere may be rendering them right now).
    pub async fn recover(&self) -> sqlx::Result<u64> {
        match &self.db {
            Db::Sqlite(p) => {
                let r = sqlx::query(
                    "UPDATE jobs SET status = 'queued', started_at = NULL, progress = NULL, \
                     error_estimate = NULL, frames = 0 WHERE status = 'running'",
                )
                .execute(p)
                .await?;
                Ok(r.rows_affected())
            }
            Db::Postgres(_) => Ok(0),
        }
    }

    pub async fn insert(&self, job: &NewJob) -> anyhow::Result<()> {
        let settings = serde_json::to_string(&job.settings)?;
        let reference = job
            .reference
            .as_ref()
            .map(serde_json::to_string)
            .transpose()?;
        let depends_on = job
            .reference
            .as_ref()
            .and_then(ReferenceSpec::depends_on)
            .map(|id| id.to_string());
        let spp_target = job.settings.target_spp().map(i64::from);
        let time_limit_ms = job
            .settings
            .time_limit_s
            .map(|t| (t * 1000.0).ceil() as i64);
        each_db!(self, p => {
            sqlx::query(
                "INSERT INTO jobs (id, status, priority, scene, scene_name, settings, width, height, \
                 created_at, reference, depends_on, spp_target, time_limit_ms) \
                 VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12)",
            )
            .bind(job.id.to_string())
            .bind(job.priority)
            .bind(&job.scene)
            .bind(&job.scene_name)
            .bind(&settings)
            .bind(job.resolution[0] as i64)
            .bind(job.resolution[1] as i64)
            .bind(job.created_at)
            .bind(&reference)
            .bind(&depends_on)
            .bind(spp_target)
            .bind(time_limit_ms)
            .execute(p)
            .await?;
        });
        Ok(())
    }

    /// Takes the next queued job (highest priority, then oldest) in one
    /// statement, so two workers never take the same job. A job whose
    /// reference is another job waits until that one has ended. (SQLite's
    /// renders; a farm claims batches instead, `farm/`.)
    pub async fn claim_next(&self, now: i64) -> anyhow::Result<Option<Claimed>> {
        let row: Option<(String, String, String, Option<String>)> = each_db!(self, p => {
            sqlx::query_as(
                "UPDATE jobs SET status = 'running', started_at = $1, attempts = attempts + 1, frames = 0 \
                 WHERE status = 'queued' AND id = (SELECT j.id FROM jobs j WHERE j.status = 'queued' \
                 AND NOT EXISTS (SELECT 1 FROM jobs d WHERE d.id = j.depends_on \
                 AND d.status IN ('queued', 'running')) \
                 ORDER BY j.priority DESC, j.seq ASC LIMIT 1) \
                 RETURNING id, scene, settings, reference",
            )
            .bind(now)
            .fetch_optional(p)
            .await?
        });
        let Some((id, scene, settings, reference)) = row else {
            return Ok(None);
        };
        Ok(Some(Claimed {
            id: id.parse().context("stored job id")?,
            scene,
            settings: serde_json::from_str(&settings).context("stored settings")?,
            reference: reference
                .map(|r| serde_json::from_str(&r))
                .transpose()
                .context("stored reference")?,
        }))
    }

    /// The status of a job, if it exists.
    pub async fn status(&self, id: Uuid) -> anyhow::Result<Option<Status>> {
        let s: Option<String> = each_db!(self, p => {
            sqlx::query_scalar("SELECT status FROM jobs WHERE id = $1")
                .bind(id.to_string())
                .fetch_optional(p)
                .await?
        });
        s.map(|s| Status::parse(&s).with_context(|| format!("stored status {s:?}")))
            .transpose()
    }

    pub async fn insert_comparison(
        &self,
        id: Uuid,
        created_at: i64,
        body: &serde_json::Value,
    ) -> anyhow::Result<()> {
        each_db!(self, p => {
            sqlx::query("INSERT INTO comparisons (id, created_at, body) VALUES ($1, $2, $3)")
                .bind(id.to_string())
                .bind(created_at)
                .bind(body.to_string())
                .execute(p)
                .await?;
        });
        Ok(())
    }

    /// A comparison's stored body and creation time.
    pub async fn comparison(&self, id: Uuid) -> anyhow::Result<Option<(serde_json::Value, i64)>> {
        let row: Option<(String, i64)> = each_db!(self, p => {
            sqlx::query_as("SELECT body, created_at FROM comparisons WHERE id = $1")
                .bind(id.to_string())
                .fetch_optional(p)
                .await?
        });
        row.map(|(b, t)| Ok((serde_json::from_str(&b).context("stored comparison")?, t)))
            .transpose()
    }

    pub async fn get(&self, id: Uuid) -> anyhow::Result<Option<JobView>> {
        let row: Option<JobRow> = each_db!(self, p => {
            sqlx::query_as(&format!("SELECT {COLUMNS} FROM jobs WHERE id = $1"))
                .bind(id.to_string())
                .fetch_optional(p)
                .await?
        });
        row.map(view_of).transpose()
    }

    /// A page of jobs, newest first, and how many match in all.
    pub async fn list(
        &self,
        status: Option<Status>,
        limit: u32,
        offset: u64,
    ) -> anyhow::Result<(Vec<JobView>, u64)> {
        // One statement for both: a null status matches every job.
        let status = status.map(Status::as_str);
        let (rows, total): (Vec<JobRow>, i64) = each_db!(self, p => {
            let rows = sqlx::query_as(&format!(
                "SELECT {COLUMNS} FROM jobs WHERE ($1 IS NULL OR status = $1) \
                 ORDER BY seq DESC LIMIT $2 OFFSET $3"
            ))
            .bind(status)
            .bind(limit as i64)
            .bind(offset as i64)
            .fetch_all(p)
            .await?;
            let total = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE ($1 IS NULL OR status = $1)")
                .bind(status)
                .fetch_one(p)
                .await?;
            (rows, total)
        });
        let jobs = rows
            .into_iter()
            .map(view_of)
            .collect::<anyhow::Result<_>>()?;
        Ok((jobs, total as u64))
    }

    /// Unfinished jobs (queued, in the order they will run, then running):
    /// they get their live entry when the server starts.
    pub async fn unfinished(&self) -> anyhow::Result<Vec<JobView>> {
        let rows: Vec<JobRow> = each_db!(self, p => {
            sqlx::query_as(&format!(
                "SELECT {COLUMNS} FROM jobs WHERE status IN ('queued', 'running') \
                 ORDER BY status ASC, priority DESC, seq ASC"
            ))
            .fetch_all(p)
            .await?
        });
        rows.into_iter().map(view_of).collect()
    }

    pub async fn count_by_status(&self) -> sqlx::Result<Vec<(String, i64)>> {
        each_db!(self, p => {
            sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                .fetch_all(p)
                .await
        })
    }

    pub async fn count_queued(&self) -> sqlx::Result<i64> {
        each_db!(self, p => {
            sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
                .fetch_one(p)
                .await
        })
    }

    /// Records a running job's progress (only while it is still running).
    pub async fn update_progress(
        &self,
        id: Uuid,
        progress: &ProgressView,
        error_estimate: Option<ErrorView>,
        warnings: &[String],
        frames: u64,
    ) -> anyhow::Result<()> {
        let progress = serde_json::to_string(progress)?;
        let estimate = error_estimate
            .map(|e| serde_json::to_string(&e))
            .transpose()?;
        let warnings = serde_json::to_string(warnings)?;
        each_db!(self, p => {
            sqlx::query(
                "UPDATE jobs SET progress = $1, error_estimate = $2, warnings = $3, frames = $4 \
                 WHERE id = $5 AND status = 'running'",
            )
            .bind(&progress)
            .bind(&estimate)
            .bind(&warnings)
            .bind(frames as i64)
            .bind(id.to_string())
            .execute(p)
            .await?;
        });
        Ok(())
    }

    /// Ends a run: completed, failed or canceled. In PostgreSQL the job's
    /// batches go in the same transaction, and its merged sums in
    /// `results` too unless kept (`--keep-results`); a batch still being
    /// rendered is refused its write-back.
    pub async fn finish(&self, id: Uuid, f: &Finish<'_>) -> anyhow::Result<()> {
        const END: &str = "UPDATE jobs SET status = $1, progress = $2, error_estimate = $3, \
             warnings = $4, error = $5, frames = $6, has_image = $7, finished_at = $8 WHERE id = $9";
        let progress = serde_json::to_string(f.progress)?;
        let estimate = f
            .error_estimate
            .map(|e| serde_json::to_string(&e))
            .transpose()?;
        let warnings = serde_json::to_string(f.warnings)?;
        let error = f.error.map(serde_json::to_string).transpose()?;
        match &self.db {
            Db::Sqlite(p) => {
                sqlx::query(END)
                    .bind(f.status.as_str())
                    .bind(&progress)
                    .bind(&estimate)
                    .bind(&warnings)
                    .bind(&error)
                    .bind(f.frames as i64)
                    .bind(f.has_image)
                    .bind(f.at)
                    .bind(id.to_string())
                    .execute(p)
                    .await?;
            }
            Db::Postgres(p) => {
                let mut tx = p.begin().await?;
                sqlx::query(END)
                    .bind(f.status.as_str())
                    .bind(&progress)
                    .bind(&estimate)
                    .bind(&warnings)
                    .bind(&error)
                    .bind(f.frames as i64)
                    .bind(f.has_image)
                    .bind(f.at)
                    .bind(id.to_string())
                    .execute(&mut *tx)
                    .await?;
                sqlx::query("DELETE FROM batches WHERE job_id = $1")
                    .bind(id.to_string())
                    .execute(&mut *tx)
                    .await?;
                if !self.keep_results {
                    sqlx::query("DELETE FROM results WHERE job_id = $1")
                        .bind(id.to_string())
                        .execute(&mut *tx)
                        .await?;
                }
                tx.commit().await?;
            }
        }
        Ok(())
    }

    /// Cancels a job that has not started; false if it was not queued.
    pub async fn cancel_queued(&self, id: Uuid, at: i64) -> sqlx::Result<bool> {
        each_db!(self, p => {
            let r = sqlx::query(
                "UPDATE jobs SET status = 'canceled', finished_at = $1 WHERE id = $2 AND status = 'queued'",
            )
            .bind(at)
            .bind(id.to_string())
            .execute(p)
            .await?;
            Ok(r.rows_affected() == 1)
        })
    }

    /// Asks a running job to stop. SQLite: nothing to do (the render in
    /// this process sees the job's cancel flag). PostgreSQL: workers
    /// anywhere see it within a second, and the server ends the job.
    pub async fn request_cancel(&self, id: Uuid) -> sqlx::Result<()> {
        if let Db::Postgres(p) = &self.db {
            super::farm::Farm::new(p.clone()).request_cancel(id).await?;
        }
        Ok(())
    }

    /// Puts a running job back in the queue (the server is stopping;
    /// SQLite's renders only: a farm's jobs go on without this server).
    pub async fn requeue(&self, id: Uuid) -> sqlx::Result<()> {
        each_db!(self, p => {
            sqlx::query(
                "UPDATE jobs SET status = 'queued', started_at = NULL, progress = NULL, \
                 error_estimate = NULL, frames = 0 WHERE id = $1 AND status = 'running'",
            )
            .bind(id.to_string())
            .execute(p)
            .await?;
        });
        Ok(())
    }
}

fn view_of(r: JobRow) -> anyhow::Result<JobView> {
    let id: Uuid = r.id.parse().context("stored job id")?;
    let settings: Settings = serde_json::from_str(&r.settings).context("stored settings")?;
    let progress = match r.progress {
        Some(p) => serde_json::from_str(&p).context("stored progress")?,
        None => ProgressView::queued(&settings),
    };
    Ok(JobView {
        id,
        status: Status::parse(&r.status)
            .with_context(|| format!("stored status {:?}", r.status))?,
        priority: r.priority,
        scene: r.scene_name,
        resolution: [r.width as u32, r.height as u32],
        settings,
        created_at: rfc3339(r.created_at),
        started_at: r.started_at.map(rfc3339),
        finished_at: r.finished_at.map(rfc3339),
        progress,
        error_estimate: r
            .error_estimate
            .map(|e| serde_json::from_str(&e))
            .transpose()
            .context("stored error estimate")?,
        warnings: serde_json::from_str(&r.warnings).context("stored warnings")?,
        error: r
            .error
            .map(|e| serde_json::from_str(&e))
            .transpose()
            .context("stored error")?,
        frames: r.frames as u64,
        attempts: r.attempts as u32,
        has_image: r.has_image,
        reference: r
            .reference
            .map(|e| serde_json::from_str(&e))
            .transpose()
            .context("stored reference")?,
        links: Links::of(id),
    })
}
