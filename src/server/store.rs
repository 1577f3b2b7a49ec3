//! The durable store: jobs in SQLite through sqlx (plain SQL, nothing
//! SQLite-only in the queries but `RETURNING`, which PostgreSQL has too),
//! images as files under the data dir.
//!
//! Every state change is one statement, so a crash (even `kill -9`) leaves
//! each job in exactly one state; [`Store::recover`] then puts jobs that were
//! running back in the queue.

use super::model::{rfc3339, ErrorView, JobFailure, JobView, Links, ProgressView, Status};
use super::reference::ReferenceSpec;
use crate::render::Settings;
use anyhow::Context;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
use std::path::{Path, PathBuf};
use std::time::Duration;
use uuid::Uuid;

const SCHEMA: &str = r#"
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
    depends_on     TEXT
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

/// Columns added after the first release, for stores made before them.
const ADDED_COLUMNS: &[(&str, &str)] = &[("reference", "TEXT"), ("depends_on", "TEXT")];

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
    dir: PathBuf,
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
    /// Opens (creating if needed) the store in `dir`.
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
        sqlx::raw_sql(SCHEMA)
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
            pool,
            dir: dir.to_path_buf(),
        })
    }

    /// One small real write (a row of its own), so a full or read-only
    /// database shows as an error: for `/healthz`.
    pub async fn probe_write(&self) -> anyhow::Result<()> {
        sqlx::query("INSERT OR REPLACE INTO health (id, at) VALUES (1, ?)")
            .bind(super::model::now_ms())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// The folder of a job's images.
    pub fn job_dir(&self, id: Uuid) -> PathBuf {
        self.dir.join("jobs").join(id.to_string())
    }

    /// The folder of uploaded references.
    pub fn references_dir(&self) -> PathBuf {
        self.dir.join("references")
    }

    /// Jobs left running by a crash go back to the queue, from scratch.
    pub async fn recover(&self) -> sqlx::Result<u64> {
        let r = sqlx::query(
            "UPDATE jobs SET status = 'queued', started_at = NULL, progress = NULL, \
             error_estimate = NULL, frames = 0 WHERE status = 'running'",
        )
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    pub async fn insert(&self, job: &NewJob) -> anyhow::Result<()> {
        sqlx::query(
            "INSERT INTO jobs (id, status, priority, scene, scene_name, settings, width, height, \
             created_at, reference, depends_on) VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(job.id.to_string())
        .bind(job.priority)
        .bind(&job.scene)
        .bind(&job.scene_name)
        .bind(serde_json::to_string(&job.settings)?)
        .bind(job.resolution[0] as i64)
        .bind(job.resolution[1] as i64)
        .bind(job.created_at)
        .bind(
            job.reference
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?,
        )
        .bind(
            job.reference
                .as_ref()
                .and_then(ReferenceSpec::depends_on)
                .map(|id| id.to_string()),
        )
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Takes the next queued job (highest priority, then oldest) in one
    /// statement, so two workers never take the same job. A job whose
    /// reference is another job waits until that one has ended.
    pub async fn claim_next(&self, now: i64) -> anyhow::Result<Option<Claimed>> {
        let row = sqlx::query(
            "UPDATE jobs SET status = 'running', started_at = ?, attempts = attempts + 1, frames = 0 \
             WHERE status = 'queued' AND id = (SELECT j.id FROM jobs j WHERE j.status = 'queued' \
             AND NOT EXISTS (SELECT 1 FROM jobs d WHERE d.id = j.depends_on \
             AND d.status IN ('queued', 'running')) \
             ORDER BY j.priority DESC, j.seq ASC LIMIT 1) \
             RETURNING id, scene, settings, reference",
        )
        .bind(now)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let id: String = row.try_get("id")?;
        let scene: String = row.try_get("scene")?;
        let settings: String = row.try_get("settings")?;
        let reference: Option<String> = row.try_get("reference")?;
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
        let s: Option<String> = sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?")
            .bind(id.to_string())
            .fetch_optional(&self.pool)
            .await?;
        s.map(|s| Status::parse(&s).with_context(|| format!("stored status {s:?}")))
            .transpose()
    }

    pub async fn insert_comparison(
        &self,
        id: Uuid,
        created_at: i64,
        body: &serde_json::Value,
    ) -> anyhow::Result<()> {
        sqlx::query("INSERT INTO comparisons (id, created_at, body) VALUES (?, ?, ?)")
            .bind(id.to_string())
            .bind(created_at)
            .bind(body.to_string())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// A comparison's stored body and creation time.
    pub async fn comparison(&self, id: Uuid) -> anyhow::Result<Option<(serde_json::Value, i64)>> {
        let row: Option<(String, i64)> =
            sqlx::query_as("SELECT body, created_at FROM comparisons WHERE id = ?")
                .bind(id.to_string())
                .fetch_optional(&self.pool)
                .await?;
        row.map(|(b, t)| Ok((serde_json::from_str(&b).context("stored comparison")?, t)))
            .transpose()
    }

    pub async fn get(&self, id: Uuid) -> anyhow::Result<Option<JobView>> {
        let row = sqlx::query(&format!("SELECT {COLUMNS} FROM jobs WHERE id = ?"))
            .bind(id.to_string())
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| view_of(&r)).transpose()
    }

    /// A page of jobs, newest first, and how many match in all.
    pub async fn list(
        &self,
        status: Option<Status>,
        limit: u32,
        offset: u64,
    ) -> anyhow::Result<(Vec<JobView>, u64)> {
        let (rows, total) = match status {
            Some(s) => {
                let rows = sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM jobs WHERE status = ? ORDER BY seq DESC LIMIT ? OFFSET ?"
                ))
                .bind(s.as_str())
                .bind(limit as i64)
                .bind(offset as i64)
                .fetch_all(&self.pool)
                .await?;
                let total: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = ?")
                    .bind(s.as_str())
                    .fetch_one(&self.pool)
                    .await?;
                (rows, total)
            }
            None => {
                let rows = sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM jobs ORDER BY seq DESC LIMIT ? OFFSET ?"
                ))
                .bind(limit as i64)
                .bind(offset as i64)
                .fetch_all(&self.pool)
                .await?;
                let total: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs")
                    .fetch_one(&self.pool)
                    .await?;
                (rows, total)
            }
        };
        let jobs = rows.iter().map(view_of).collect::<anyhow::Result<_>>()?;
        Ok((jobs, total as u64))
    }

    /// Ids of the queued jobs, in the order they will run.
    pub async fn queued(&self) -> anyhow::Result<Vec<JobView>> {
        let rows = sqlx::query(&format!(
            "SELECT {COLUMNS} FROM jobs WHERE status = 'queued' ORDER BY priority DESC, seq ASC"
        ))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(view_of).collect()
    }

    pub async fn count_by_status(&self) -> sqlx::Result<Vec<(String, i64)>> {
        sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
            .fetch_all(&self.pool)
            .await
    }

    pub async fn count_queued(&self) -> sqlx::Result<i64> {
        sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
            .fetch_one(&self.pool)
            .await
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
        sqlx::query(
            "UPDATE jobs SET progress = ?, error_estimate = ?, warnings = ?, frames = ? \
             WHERE id = ? AND status = 'running'",
        )
        .bind(serde_json::to_string(progress)?)
        .bind(
            error_estimate
                .map(|e| serde_json::to_string(&e))
                .transpose()?,
        )
        .bind(serde_json::to_string(warnings)?)
        .bind(frames as i64)
        .bind(id.to_string())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Ends a run: completed, failed or canceled.
    pub async fn finish(&self, id: Uuid, f: &Finish<'_>) -> anyhow::Result<()> {
        sqlx::query(
            "UPDATE jobs SET status = ?, progress = ?, error_estimate = ?, warnings = ?, error = ?, \
             frames = ?, has_image = ?, finished_at = ? WHERE id = ?",
        )
        .bind(f.status.as_str())
        .bind(serde_json::to_string(f.progress)?)
        .bind(f.error_estimate.map(|e| serde_json::to_string(&e)).transpose()?)
        .bind(serde_json::to_string(f.warnings)?)
        .bind(f.error.map(serde_json::to_string).transpose()?)
        .bind(f.frames as i64)
        .bind(f.has_image)
        .bind(f.at)
        .bind(id.to_string())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Cancels a job that has not started; false if it was not queued.
    pub async fn cancel_queued(&self, id: Uuid, at: i64) -> sqlx::Result<bool> {
        let r = sqlx::query(
            "UPDATE jobs SET status = 'canceled', finished_at = ? WHERE id = ? AND status = 'queued'",
        )
        .bind(at)
        .bind(id.to_string())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Puts a running job back in the queue (the server is stopping).
    pub async fn requeue(&self, id: Uuid) -> sqlx::Result<()> {
        sqlx::query(
            "UPDATE jobs SET status = 'queued', started_at = NULL, progress = NULL, \
             error_estimate = NULL, frames = 0 WHERE id = ? AND status = 'running'",
        )
        .bind(id.to_string())
        .execute(&self.pool)
        .await?;
        Ok(())
    }
}

fn view_of(r: &sqlx::sqlite::SqliteRow) -> anyhow::Result<JobView> {
    let id: String = r.try_get("id")?;
    let id: Uuid = id.parse().context("stored job id")?;
    let status: String = r.try_get("status")?;
    let settings: String = r.try_get("settings")?;
    let settings: Settings = serde_json::from_str(&settings).context("stored settings")?;
    let progress: Option<String> = r.try_get("progress")?;
    let progress = match progress {
        Some(p) => serde_json::from_str(&p).context("stored progress")?,
        None => ProgressView::queued(&settings),
    };
    let error_estimate: Option<String> = r.try_get("error_estimate")?;
    let warnings: String = r.try_get("warnings")?;
    let error: Option<String> = r.try_get("error")?;
    let started_at: Option<i64> = r.try_get("started_at")?;
    let finished_at: Option<i64> = r.try_get("finished_at")?;
    let width: i64 = r.try_get("width")?;
    let height: i64 = r.try_get("height")?;
    let frames: i64 = r.try_get("frames")?;
    let attempts: i64 = r.try_get("attempts")?;
    let reference: Option<String> = r.try_get("reference")?;
    Ok(JobView {
        id,
        status: Status::parse(&status).with_context(|| format!("stored status {status:?}"))?,
        priority: r.try_get("priority")?,
        scene: r.try_get("scene_name")?,
        resolution: [width as u32, height as u32],
        settings,
        created_at: rfc3339(r.try_get("created_at")?),
        started_at: started_at.map(rfc3339),
        finished_at: finished_at.map(rfc3339),
        progress,
        error_estimate: error_estimate
            .map(|e| serde_json::from_str(&e))
            .transpose()
            .context("stored error estimate")?,
        warnings: serde_json::from_str(&warnings).context("stored warnings")?,
        error: error
            .map(|e| serde_json::from_str(&e))
            .transpose()
            .context("stored error")?,
        frames: frames as u64,
        attempts: attempts as u32,
        has_image: r.try_get("has_image")?,
        reference: reference
            .map(|e| serde_json::from_str(&e))
            .transpose()
            .context("stored reference")?,
        links: Links::of(id),
    })
}
