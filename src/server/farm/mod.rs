//! The render farm: one job across many machines, on PostgreSQL.
//!
//! A job is cut into **batches**: a range of sample indices
//! `first..first + count` over the whole image. Every sample is a function
//! of (seed, pixel, sample index, dimension), so a batch rendered anywhere
//! is the same numbers it would be in one process, and the job's film is
//! the sum of its batches' films.
//!
//! - A worker (`radiant worker`, or the server's own unless `--no-render`)
//!   **claims** a batch in one transaction: a batch whose lease expired (a
//!   worker died) first, else a new range cut from the job's
//!   `next_sample`, the job chosen by priority, then the fewest batches in
//!   flight (so jobs share workers), then age. An expired batch is
//!   locked with `SELECT … FOR UPDATE SKIP LOCKED` (claimers never wait
//!   for each other's batches); a job's row is locked waiting (claimers of
//!   one job take turns cutting ranges from it, a few statements each,
//!   rather than passing over the job everyone should be on). A batch is sized by the worker to take at least `--batch-s`
//!   seconds on it (its first batch of a job is 1 sample per pixel, to
//!   measure), longer until moving it costs at most `--max-overhead` of
//!   its render time, and no more than the worker's share of what is left
//!   of the job beside the workers on it now.
//! - While it renders it holds a **lease** (`lease_until`, on the
//!   database's clock), renewed every third of it, and checks several
//!   times a second that the job still runs (cancel) and the batch is
//!   still its own.
//! - It writes back the batch's un-normalized film sums (sum and sum of
//!   squares per pixel and channel, f64: 48 bytes a pixel) with the batch
//!   marked done, in one statement that holds only if the batch is still
//!   its own (its claim token): a batch whose lease expired and was
//!   claimed again is written once, by one of the two.
//! - While it renders the next batch, the last one is written back (one
//!   write in flight at most): moving the film costs the render threads
//!   only the claim.
//! - The server (`coordinator.rs`) **merges** done batches lazily: one
//!   statement marks them `merged` and returns them, and they are added
//!   to the job's film in memory, from which it publishes progress,
//!   frames and events. Once 16 merged batches wait (or a minute passed,
//!   and at the end with `--keep-results`) the film is written to the job's `results` row
//!   and the merged batches folded into it deleted, in one transaction.
//!   So a batch is done, merged or in `results`, never two of them, and a
//!   restarted server starts from `results` plus the merged batches. The
//!   job's end deletes its batches and its `results` row, unless
//!   `--keep-results` (then the film is checkpointed at the end and kept:
//!   the exact merged sums its images were made from).
//!
//! Time-limited jobs (`spp: null`): batches are issued, each no longer
//! than the time left, until `started_at + time_limit_s` on the database's
//! clock; batches in flight then are finished and merged; a batch whose
//! worker died after that is dropped, not issued again. The job completes
//! when its time is spent and no batch is in flight, with what is merged
//! (its spp is the samples merged).

pub mod coordinator;
pub mod worker;

use crate::render::{Film, Settings};
use anyhow::Context;
use sqlx::PgPool;
use std::time::Duration;
use uuid::Uuid;

pub use worker::{run as run_worker, BatchArgs, WorkerArgs};

/// Bytes of one pixel in a batch's or a result's sums: sum and sum of
/// squares of three channels, f64, little-endian.
pub const PIXEL_BYTES: usize = 48;

/// The film's sums as bytes (see [`PIXEL_BYTES`]).
pub fn encode_sums(film: &Film) -> Vec<u8> {
    let mut out = Vec::with_capacity(film.pixels.len() * PIXEL_BYTES);
    for a in &film.pixels {
        for v in a.sum.iter().chain(&a.sum2) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Adds sums encoded by [`encode_sums`] into `film`'s pixels.
pub fn add_sums(film: &mut Film, bytes: &[u8]) -> anyhow::Result<()> {
    if bytes.len() != film.pixels.len() * PIXEL_BYTES {
        anyhow::bail!(
            "a batch of {} bytes for a {}×{} film ({} expected)",
            bytes.len(),
            film.width,
            film.height,
            film.pixels.len() * PIXEL_BYTES
        );
    }
    for (a, px) in film.pixels.iter_mut().zip(bytes.chunks_exact(PIXEL_BYTES)) {
        let mut v = px
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8])));
        for k in 0..3 {
            a.sum[k] += v.next().unwrap_or(0.0);
        }
        for k in 0..3 {
            a.sum2[k] += v.next().unwrap_or(0.0);
        }
    }
    Ok(())
}

/// Whether an error is the database being away for a while (a lost,
/// refused or timed-out connection, a server shutting down or starting),
/// not something wrong with the request: what the farm waits out with
/// backoff instead of failing a job.
pub fn is_transient(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        if c.downcast_ref::<std::io::Error>().is_some() {
            return true;
        }
        let Some(e) = c.downcast_ref::<sqlx::Error>() else {
            return false;
        };
        match e {
            sqlx::Error::Io(_)
            | sqlx::Error::Tls(_)
            | sqlx::Error::PoolTimedOut
            | sqlx::Error::PoolClosed
            | sqlx::Error::WorkerCrashed
            | sqlx::Error::Protocol(_) => true,
            // Class 08: connection exceptions; 57P01-57P03: the server is
            // shutting down or starting; 53300: too many connections.
            sqlx::Error::Database(d) => d.code().is_some_and(|c| {
                c.starts_with("08") || matches!(&*c, "57P01" | "57P02" | "57P03" | "53300")
            }),
            _ => false,
        }
    })
}

/// What a claim got.
#[derive(Debug)]
pub enum Claimed {
    Batch(Claim),
    /// Nothing to render now.
    Idle,
}

/// A claimed batch.
#[derive(Clone, Debug)]
pub struct Claim {
    pub batch: i64,
    /// This claim's token: the write-back holds only with it.
    pub token: String,
    pub job: Uuid,
    pub settings: Settings,
    pub first: u32,
    pub count: u32,
    /// The batch was claimed before by a worker whose lease expired.
    pub reclaimed: bool,
}

/// What a worker measured of a batch, written back with its sums.
#[derive(Clone, Copy, Debug, Default)]
pub struct BatchStats {
    pub rays: u64,
    pub shadow_rays: u64,
    pub nan: u64,
    pub render_ms: u64,
}

/// What is left of a job when a worker cuts a batch from it.
#[derive(Debug, Clone, Copy)]
pub struct Left {
    /// Samples per pixel not yet cut (None: no count, a time limit).
    pub samples: Option<u64>,
    /// Seconds of the time limit left (None: no time limit).
    pub seconds: Option<f64>,
    /// Batches of the job other workers are rendering now.
    pub others: u32,
}

/// How a worker sizes the batches it cuts.
pub trait Sizer {
    /// Samples per pixel of the next batch of `job` for this worker.
    fn size(&self, job: Uuid, left: Left) -> u32;
}

/// The farm's queries on a PostgreSQL pool.
#[derive(Clone)]
pub struct Farm {
    pub pool: PgPool,
}

/// A job's running state as the coordinator reads it.
#[derive(Debug, sqlx::FromRow)]
pub struct RunningJob {
    pub id: String,
    pub cancel_requested: bool,
    pub failure: Option<String>,
    pub started_at: Option<i64>,
    pub spp_target: Option<i64>,
    pub time_limit_ms: Option<i64>,
    pub warnings: String,
    pub now: i64,
}

/// A done batch, as the coordinator merges it.
#[derive(sqlx::FromRow)]
pub struct DoneBatch {
    pub id: i64,
    pub first: i64,
    pub count: i64,
    pub sums: Option<Vec<u8>>,
    pub rays: i64,
    pub shadow_rays: i64,
    pub nan: i64,
    pub render_ms: i64,
    pub claims: i64,
}

/// A job's merged film sums and totals (`results`).
#[derive(Clone, Debug, Default, sqlx::FromRow)]
pub struct Totals {
    pub samples: i64,
    pub batches: i64,
    pub rays: i64,
    pub shadow_rays: i64,
    pub nan: i64,
    pub render_ms: i64,
    /// Claims of merged batches past their first: batches whose worker
    /// died (or let go) and that another rendered.
    pub reclaims: i64,
}

/// A job new ranges may be cut from: not ended, not being canceled or
/// failed, samples left, time left, its reference job (if any) ended.
const OPEN_JOB: &str = "j.status IN ('queued', 'running') AND NOT j.cancel_requested \
     AND j.failure IS NULL \
     AND (j.spp_target IS NULL OR j.next_sample < j.spp_target) \
     AND (j.time_limit_ms IS NULL OR j.started_at IS NULL \
          OR j.started_at + j.time_limit_ms > radiant_now_ms()) \
     AND NOT EXISTS (SELECT 1 FROM jobs d WHERE d.id = j.depends_on \
          AND d.status IN ('queued', 'running'))";

/// The advisory lock of the farm's server: one per database (two would
/// each merge into a film of their own).
const SERVER_LOCK: i64 = 0x7261_6469_616e_7402;

/// Takes the database's server lock on a connection of its own, held while
/// it is open (PostgreSQL drops it when the session ends: a crash or
/// `kill -9` included).
pub async fn lock_server(pool: &PgPool) -> anyhow::Result<sqlx::PgConnection> {
    let mut conn = pool.acquire().await?.detach();
    // A server killed a moment ago: its session ends once PostgreSQL sees
    // the socket closed.
    let started = std::time::Instant::now();
    loop {
        let got: bool = sqlx::query_scalar("SELECT pg_try_advisory_lock($1)")
            .bind(SERVER_LOCK)
            .fetch_one(&mut conn)
            .await?;
        if got || started.elapsed() > Duration::from_secs(5) {
            if got {
                return Ok(conn);
            }
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    {
        anyhow::bail!(
            "the database is in use by another radiant server: one server per database (workers are `radiant worker`)"
        );
    }
}

/// Waits until `stop` turns true (a future that holds no borrow of it, so
/// the task stays `Send`).
async fn stopped(stop: &mut tokio::sync::watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

fn ms(d: Duration) -> i64 {
    d.as_millis().min(i64::MAX as u128) as i64
}

impl Farm {
    pub fn new(pool: PgPool) -> Farm {
        Farm { pool }
    }

    /// Claims a batch for `worker` (see the module's doc), or None when
    /// there is nothing to render now.
    pub async fn claim(
        &self,
        worker: &str,
        lease: Duration,
        sizer: &(dyn Sizer + Sync),
    ) -> anyhow::Result<Claimed> {
        let token = Uuid::new_v4().simple().to_string();
        let mut tx = self.pool.begin().await?;
        // A batch a worker let go of (it stopped) or whose lease expired
        // (it died), of a job that still runs and whose time is not spent.
        let again: Option<(i64, String, String, i64, i64)> = sqlx::query_as(
            "SELECT b.id, b.job_id, j.settings, b.first, b.count FROM batches b \
             JOIN jobs j ON j.id = b.job_id \
             WHERE j.status = 'running' AND NOT j.cancel_requested AND j.failure IS NULL \
             AND (b.status = 'open' OR (b.status = 'claimed' AND b.lease_until < radiant_now_ms())) \
             AND (j.time_limit_ms IS NULL OR j.started_at + j.time_limit_ms > radiant_now_ms()) \
             ORDER BY j.priority DESC, j.seq ASC, b.first ASC \
             LIMIT 1 FOR UPDATE OF b SKIP LOCKED",
        )
        .fetch_optional(&mut *tx)
        .await?;
        if let Some((batch, job, settings, first, count)) = again {
            sqlx::query(
                "UPDATE batches SET status = 'claimed', token = $1, worker = $2, \
                 lease_until = radiant_now_ms() + $3, claims = claims + 1 WHERE id = $4",
            )
            .bind(&token)
            .bind(worker)
            .bind(ms(lease))
            .bind(batch)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            return Ok(Claimed::Batch(Claim {
                batch,
                token,
                job: job.parse().context("stored job id")?,
                settings: serde_json::from_str(&settings).context("stored settings")?,
                first: first as u32,
                count: count as u32,
                reclaimed: true,
            }));
        }
        // A new range of the job that should get the next worker. Its row
        // is locked waiting, not skipped: another claimer holds it only
        // while it cuts a range (a few statements), and skipping it would
        // give this worker a lower-priority job for a whole batch. After
        // the wait the row is checked again, and passed over if it no
        // longer qualifies.
        #[allow(clippy::type_complexity)]
        let job: Option<(String, String, i64, Option<i64>, Option<i64>, Option<i64>, i64, i64)> =
            sqlx::query_as(&format!(
                "SELECT j.id, j.settings, j.next_sample, j.spp_target, j.time_limit_ms, \
                 j.started_at, radiant_now_ms(), \
                 (SELECT COUNT(*) FROM batches b WHERE b.job_id = j.id AND b.status = 'claimed' \
                  AND b.worker IS DISTINCT FROM $1) \
                 FROM jobs j WHERE {OPEN_JOB} \
                 ORDER BY j.priority DESC, \
                 (SELECT COUNT(*) FROM batches b WHERE b.job_id = j.id AND b.status = 'claimed') ASC, \
                 j.seq ASC \
                 LIMIT 1 FOR UPDATE OF j"
            ))
            .bind(worker)
            .fetch_optional(&mut *tx)
            .await?;
        let Some((job, settings, next, target, limit_ms, started, now, others)) = job else {
            tx.commit().await?;
            return Ok(Claimed::Idle);
        };
        let id: Uuid = job.parse().context("stored job id")?;
        let samples_left = target.map(|t| (t - next).max(0) as u64);
        let seconds_left = limit_ms.map(|l| (started.unwrap_or(now) + l - now) as f64 / 1000.0);
        let left = Left {
            samples: samples_left,
            seconds: seconds_left,
            others: others.clamp(0, u32::MAX as i64) as u32,
        };
        let count = sizer.size(id, left).max(1);
        let count = samples_left.map_or(count, |l| count.min(l.min(u32::MAX as u64) as u32));
        // Sample indices are u32 (the samplers' index).
        let count = count.min((u32::MAX as i64 - next).clamp(0, u32::MAX as i64) as u32);
        if count == 0 {
            return Ok(Claimed::Idle);
        }
        sqlx::query(
            "UPDATE jobs SET next_sample = next_sample + $1, status = 'running', \
             started_at = COALESCE(started_at, radiant_now_ms()), \
             attempts = CASE WHEN status = 'queued' THEN attempts + 1 ELSE attempts END \
             WHERE id = $2",
        )
        .bind(count as i64)
        .bind(&job)
        .execute(&mut *tx)
        .await?;
        let batch: i64 = sqlx::query_scalar(
            "INSERT INTO batches (job_id, first, count, status, token, worker, lease_until, claims) \
             VALUES ($1, $2, $3, 'claimed', $4, $5, radiant_now_ms() + $6, 1) RETURNING id",
        )
        .bind(&job)
        .bind(next)
        .bind(count as i64)
        .bind(&token)
        .bind(worker)
        .bind(ms(lease))
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Claimed::Batch(Claim {
            batch,
            token,
            job: id,
            settings: serde_json::from_str(&settings).context("stored settings")?,
            first: next as u32,
            count,
            reclaimed: false,
        }))
    }

    /// Extends the lease; false when the batch is no longer this claim's.
    pub async fn renew(&self, c: &Claim, lease: Duration) -> sqlx::Result<bool> {
        let r = sqlx::query(
            "UPDATE batches SET lease_until = radiant_now_ms() + $1 \
             WHERE id = $2 AND token = $3 AND status = 'claimed'",
        )
        .bind(ms(lease))
        .bind(c.batch)
        .bind(&c.token)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Whether the render of this claim should go on: the job runs, is not
    /// being canceled, and the batch is still this claim's.
    pub async fn should_go_on(&self, c: &Claim) -> sqlx::Result<bool> {
        let go: Option<bool> = sqlx::query_scalar(
            "SELECT j.status = 'running' AND NOT j.cancel_requested AND j.failure IS NULL \
             AND EXISTS (SELECT 1 FROM batches b WHERE b.id = $1 AND b.token = $2 \
                 AND b.status = 'claimed') \
             FROM jobs j WHERE j.id = $3",
        )
        .bind(c.batch)
        .bind(&c.token)
        .bind(c.job.to_string())
        .fetch_optional(&self.pool)
        .await?;
        Ok(go.unwrap_or(false))
    }

    /// Writes the batch's sums back and marks it done, in one statement
    /// that holds only while the batch is this claim's; false if it was
    /// not (claimed again after the lease expired, or the job ended).
    pub async fn complete(&self, c: &Claim, sums: &[u8], s: BatchStats) -> sqlx::Result<bool> {
        let r = sqlx::query(
            "UPDATE batches SET status = 'done', sums = $1, rays = $2, shadow_rays = $3, nan = $4, \
             render_ms = $5, lease_until = NULL WHERE id = $6 AND token = $7 AND status = 'claimed'",
        )
        .bind(sums)
        .bind(s.rays as i64)
        .bind(s.shadow_rays as i64)
        .bind(s.nan as i64)
        .bind(s.render_ms as i64)
        .bind(c.batch)
        .bind(&c.token)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Lets go of a claimed batch (the worker stops): the next claimer
    /// takes it at once instead of after the lease.
    pub async fn release(&self, c: &Claim) -> sqlx::Result<()> {
        sqlx::query(
            "UPDATE batches SET status = 'open', token = NULL, worker = NULL, lease_until = NULL \
             WHERE id = $1 AND token = $2 AND status = 'claimed'",
        )
        .bind(c.batch)
        .bind(&c.token)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// The scene text of a job.
    pub async fn scene(&self, job: Uuid) -> sqlx::Result<Option<String>> {
        sqlx::query_scalar("SELECT scene FROM jobs WHERE id = $1")
            .bind(job.to_string())
            .fetch_optional(&self.pool)
            .await
    }

    /// A worker could not render the job at all (its scene does not build
    /// there): the coordinator fails it with this.
    pub async fn fail_job(
        &self,
        job: Uuid,
        failure: &super::model::JobFailure,
    ) -> anyhow::Result<()> {
        sqlx::query(
            "UPDATE jobs SET failure = $1 WHERE id = $2 AND status = 'running' AND failure IS NULL",
        )
        .bind(serde_json::to_string(failure)?)
        .bind(job.to_string())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Records the render's warnings (the first worker to build the scene).
    pub async fn set_warnings(&self, job: Uuid, warnings: &[String]) -> anyhow::Result<()> {
        sqlx::query("UPDATE jobs SET warnings = $1 WHERE id = $2 AND status = 'running'")
            .bind(serde_json::to_string(warnings)?)
            .bind(job.to_string())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Asks the workers and the coordinator to stop a running job.
    pub async fn request_cancel(&self, job: Uuid) -> sqlx::Result<bool> {
        let r = sqlx::query(
            "UPDATE jobs SET cancel_requested = true WHERE id = $1 AND status = 'running'",
        )
        .bind(job.to_string())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// The running jobs, with the database's clock.
    pub async fn running(&self) -> sqlx::Result<Vec<RunningJob>> {
        sqlx::query_as(
            "SELECT id, cancel_requested, failure, started_at, spp_target, time_limit_ms, warnings, \
             radiant_now_ms() AS now FROM jobs WHERE status = 'running'",
        )
        .fetch_all(&self.pool)
        .await
    }

    /// Jobs with done batches waiting to be merged.
    pub async fn jobs_with_done(&self) -> sqlx::Result<Vec<String>> {
        sqlx::query_scalar("SELECT DISTINCT job_id FROM batches WHERE status = 'done'")
            .fetch_all(&self.pool)
            .await
    }

    /// Batches of a job in flight: claimed under a live lease, or let go
    /// of and waiting for a claimer.
    pub async fn in_flight(&self, job: Uuid) -> sqlx::Result<i64> {
        sqlx::query_scalar(
            "SELECT COUNT(*) FROM batches WHERE job_id = $1 AND (status = 'open' OR \
             (status = 'claimed' AND lease_until >= radiant_now_ms()))",
        )
        .bind(job.to_string())
        .fetch_one(&self.pool)
        .await
    }

    /// Drops a time-limited job's batches that will not be rendered: let
    /// go of, or their worker died, after its time was spent.
    pub async fn abandon_stale(&self, job: Uuid) -> sqlx::Result<u64> {
        let r = sqlx::query(
            "DELETE FROM batches WHERE job_id = $1 AND (status = 'open' OR \
             (status = 'claimed' AND lease_until < radiant_now_ms()))",
        )
        .bind(job.to_string())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    /// A job's merged sums and totals, if any batch was merged.
    pub async fn result(&self, job: Uuid) -> sqlx::Result<Option<(Totals, Vec<u8>)>> {
        #[allow(clippy::type_complexity)]
        let row: Option<(i64, i64, i64, i64, i64, i64, i64, Vec<u8>)> = sqlx::query_as(
            "SELECT samples, batches, rays, shadow_rays, nan, render_ms, reclaims, sums FROM results \
             WHERE job_id = $1",
        )
        .bind(job.to_string())
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(
            |(samples, batches, rays, shadow_rays, nan, render_ms, reclaims, sums)| {
                (
                    Totals {
                        samples,
                        batches,
                        rays,
                        shadow_rays,
                        nan,
                        render_ms,
                        reclaims,
                    },
                    sums,
                )
            },
        ))
    }

    /// Takes the job's done batches for merging, in one statement: they
    /// are marked `merged` (their sums stay where they are, nothing is
    /// rewritten) and returned. From then on they are the coordinator's:
    /// folded into its film in memory, and deleted when a checkpoint
    /// writes that film to `results` ([`Farm::checkpoint`]). A batch is
    /// thus either done, merged or in `results`, never two of them.
    pub async fn take_done(&self, job: Uuid) -> sqlx::Result<Vec<DoneBatch>> {
        sqlx::query_as(
            "UPDATE batches SET status = 'merged' WHERE job_id = $1 AND status = 'done' \
             RETURNING id, first, count, sums, rays, shadow_rays, nan, render_ms, claims",
        )
        .bind(job.to_string())
        .fetch_all(&self.pool)
        .await
    }

    /// Writes the job's merged film and totals to `results` and deletes
    /// the merged batches folded into them (`ids`), in one transaction.
    pub async fn checkpoint(
        &self,
        job: Uuid,
        t: &Totals,
        sums: Vec<u8>,
        ids: &[i64],
    ) -> sqlx::Result<()> {
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO results (job_id, samples, batches, rays, shadow_rays, nan, render_ms, \
             reclaims, sums) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT (job_id) DO UPDATE SET \
             samples = excluded.samples, batches = excluded.batches, rays = excluded.rays, \
             shadow_rays = excluded.shadow_rays, nan = excluded.nan, render_ms = excluded.render_ms, \
             reclaims = excluded.reclaims, sums = excluded.sums",
        )
        .bind(job.to_string())
        .bind(t.samples)
        .bind(t.batches)
        .bind(t.rays)
        .bind(t.shadow_rays)
        .bind(t.nan)
        .bind(t.render_ms)
        .bind(t.reclaims)
        .bind(sums)
        .execute(&mut *tx)
        .await?;
        sqlx::query("DELETE FROM batches WHERE id = ANY($1) AND status = 'merged'")
            .bind(ids)
            .execute(&mut *tx)
            .await?;
        tx.commit().await
    }

    /// A job's merged state as stored: its `results` row plus the batches
    /// merged since (status `merged`); None when nothing was merged yet.
    /// What a (re)started coordinator begins from.
    pub async fn merged(
        &self,
        job: Uuid,
    ) -> sqlx::Result<Option<(Totals, Vec<u8>, Vec<DoneBatch>)>> {
        let result = self.result(job).await?;
        let batches: Vec<DoneBatch> = sqlx::query_as(
            "SELECT id, first, count, sums, rays, shadow_rays, nan, render_ms, claims \
             FROM batches WHERE job_id = $1 AND status = 'merged' ORDER BY id",
        )
        .bind(job.to_string())
        .fetch_all(&self.pool)
        .await?;
        Ok(match result {
            Some((t, sums)) => Some((t, sums, batches)),
            None if batches.is_empty() => None,
            None => Some((Totals::default(), Vec::new(), batches)),
        })
    }
}

/// Adds done batches to a film and its totals (CPU work: call it off the
/// async threads).
pub fn fold(
    job: Uuid,
    film: &mut Film,
    t: &mut Totals,
    batches: &[DoneBatch],
) -> anyhow::Result<()> {
    for b in batches {
        let sums = b.sums.as_deref().unwrap_or_default();
        add_sums(film, sums).with_context(|| {
            format!(
                "batch of samples {}..{} of job {job}",
                b.first,
                b.first + b.count
            )
        })?;
        t.samples += b.count;
        t.batches += 1;
        t.rays += b.rays;
        t.shadow_rays += b.shadow_rays;
        t.nan += b.nan;
        t.render_ms += b.render_ms;
        t.reclaims += (b.claims - 1).max(0);
    }
    film.set_spp(t.samples.clamp(0, u32::MAX as i64) as u32);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_round_trip_and_add() {
        let mut a = Film::new(3, 2);
        for (i, p) in a.pixels.iter_mut().enumerate() {
            p.sum = [i as f64, 0.1, -2.5e300];
            p.sum2 = [1e-300, f64::MIN_POSITIVE, 7.0];
        }
        let bytes = encode_sums(&a);
        assert_eq!(bytes.len(), 6 * PIXEL_BYTES);
        let mut b = Film::new(3, 2);
        add_sums(&mut b, &bytes).unwrap();
        add_sums(&mut b, &bytes).unwrap();
        for (x, y) in a.pixels.iter().zip(&b.pixels) {
            for k in 0..3 {
                assert_eq!(y.sum[k], 2.0 * x.sum[k]);
                assert_eq!(y.sum2[k], 2.0 * x.sum2[k]);
            }
        }
        assert!(add_sums(&mut b, &bytes[..PIXEL_BYTES]).is_err());
    }
}
