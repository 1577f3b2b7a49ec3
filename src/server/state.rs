//! The state every handler and worker shares ([`AppState`]), and what the
//! handlers of several resources ask of it: a job's freshest view, queueing
//! a checked job, room in the queue, a job's latest image and series.

use super::config::Config;
use super::error::ApiError;
use super::http::Format;
use super::model::JobView;
use super::store::{NewJob, Store};
use super::worker::{self, exr_of, Live};
use super::{auth, cors, hub, metrics};
use crate::report::Series;
use crate::scene::Loaded;
use axum::body::Bytes;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{watch, Notify, Semaphore};
use uuid::Uuid;

/// Shared by every handler and worker.
pub struct Inner {
    pub config: Config,
    pub(super) store: Store,
    pub(super) live: Mutex<HashMap<Uuid, Arc<Live>>>,
    pub(super) wake: Notify,
    pub(super) shutdown: watch::Sender<bool>,
    /// Mirrors `shutdown` for the render threads (checked per tile).
    pub(super) stopping: AtomicBool,
    pub(super) pool: Arc<rayon::ThreadPool>,
    pub(super) metrics: metrics::Metrics,
    pub(super) workers: Mutex<Vec<tokio::task::JoinHandle<()>>>,
    pub(super) scenes: serde_json::Value,
    pub(super) auth: auth::Auth,
    pub(super) cors: cors::Policy,
    /// Every live job's changes, for `GET /v1/events`.
    pub(super) hub: tokio::sync::broadcast::Sender<hub::Note>,
    /// KiB of scene JSON being parsed now: a request waits for room, so a
    /// burst of big inline scenes cannot take all the memory at once.
    pub(super) parse_budget: Semaphore,
    /// Bytes of scene text whose parsed scenes are held for queued jobs
    /// (handed to the worker instead of parsing again); past
    /// [`HELD_SCENES_BYTES`], the worker parses the stored text.
    pub(super) held_bytes: AtomicUsize,
    /// The data folder's lock, held until [`AppState::shutdown`] has closed
    /// the store (the OS drops it when the process dies, `kill -9`
    /// included).
    pub(super) lock: Mutex<Option<std::fs::File>>,
    /// With PostgreSQL: the connection holding the database's server lock
    /// (one server per database; its session ends when the process dies).
    pub(super) db_lock: Mutex<Option<sqlx::PgConnection>>,
}

/// At most this much scene text has its parsed scene kept in memory for
/// queued jobs.
pub const HELD_SCENES_BYTES: usize = 64 << 20;

/// A handle on the running server.
#[derive(Clone)]
pub struct AppState(pub(super) Arc<Inner>);

impl std::ops::Deref for AppState {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

fn shutting_down() -> ApiError {
    ApiError::Unavailable {
        message: "the server is shutting down".into(),
    }
}

impl AppState {
    pub(super) fn live(&self, id: Uuid) -> Option<Arc<Live>> {
        self.live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&id)
            .cloned()
    }

    /// Puts a job's live entry in memory unless it has one already, and
    /// returns the one that is there (the one a render updates and streams
    /// follow: there is never a second).
    pub(super) fn insert_live(&self, live: Arc<Live>) -> Arc<Live> {
        let mut map = self.live.lock().unwrap_or_else(|e| e.into_inner());
        match map.entry(live.id) {
            std::collections::hash_map::Entry::Occupied(e) => e.get().clone(),
            std::collections::hash_map::Entry::Vacant(e) => {
                hub::follow(self.hub.clone(), &live);
                e.insert(live.clone());
                live
            }
        }
    }

    pub(super) fn remove_live(&self, id: Uuid) {
        let gone = self
            .live
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&id);
        if let Some(l) = gone {
            l.drop_prepared(self);
        }
    }

    /// The live entry of a claimed job (made from the store if missing).
    pub(super) async fn live_or_load(&self, id: Uuid) -> anyhow::Result<Arc<Live>> {
        if let Some(l) = self.live(id) {
            return Ok(l);
        }
        let view = self
            .store
            .get(id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("claimed job {id} is not in the store"))?;
        Ok(self.insert_live(Live::new(view)))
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

    /// 503 once shutdown has begun.
    pub(super) fn refuse_if_stopping(&self) -> Result<(), ApiError> {
        if self.is_stopping() {
            Err(shutting_down())
        } else {
            Ok(())
        }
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
        let db_lock = self
            .db_lock
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        if let Some(c) = db_lock {
            let _ = sqlx::Connection::close(c).await;
        }
        // Another server may use the folder now.
        drop(self.lock.lock().unwrap_or_else(|e| e.into_inner()).take());
    }

    /// A receiver that turns true when shutdown begins (for a server loop
    /// started outside [`super::run`], e.g. in tests).
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }

    /// Signals everything to stop (streams end, renders cancel).
    pub fn begin_shutdown(&self) {
        self.stopping.store(true, Ordering::Relaxed);
        self.shutdown.send_replace(true);
    }

    /// The freshest view of a job: live if it is unfinished, else the store's.
    pub async fn view(&self, id: Uuid) -> Result<JobView, ApiError> {
        if let Some(live) = self.live(id) {
            return Ok(live.state.borrow().clone());
        }
        self.store
            .get(id)
            .await?
            .ok_or_else(|| ApiError::job_not_found(&id.to_string()))
    }

    /// 429 unless `n` more jobs fit in the queue (503 while stopping).
    pub async fn check_queue_room(&self, n: usize) -> Result<(), ApiError> {
        self.refuse_if_stopping()?;
        let queued = self.store.count_queued().await? as usize;
        let max = self.config.limits.max_queue;
        if queued + n > max {
            return Err(ApiError::QueueFull {
                message: if n == 1 {
                    format!(
                        "the queue is full ({queued} jobs waiting, the limit is {max}); try again later"
                    )
                } else {
                    format!(
                        "{n} more jobs do not fit in the queue ({queued} jobs waiting, the limit is {max}); try again later"
                    )
                },
            });
        }
        Ok(())
    }

    /// Stores a checked job, queues it and wakes a worker. `prepared` is
    /// its scene as parsed and imported at submission, handed to the worker
    /// so it is not parsed again (kept only while `HELD_SCENES_BYTES`
    /// allows).
    pub async fn enqueue(
        &self,
        job: NewJob,
        prepared: Option<Arc<Loaded>>,
    ) -> Result<JobView, ApiError> {
        let id = job.id;
        let text_len = job.scene.len();
        // The live entry first: a worker may claim the job the moment it is
        // in the store, and must find the entry that streams follow.
        let view = JobView::queued(&job);
        let live = Live::new(view.clone());
        if let Some(p) = prepared {
            let held = self.held_bytes.fetch_add(text_len, Ordering::Relaxed);
            if held + text_len <= HELD_SCENES_BYTES {
                live.hold_prepared(p, text_len);
            } else {
                self.held_bytes.fetch_sub(text_len, Ordering::Relaxed);
            }
        }
        self.insert_live(live);
        if let Err(e) = self.store.insert(&job).await {
            self.remove_live(id);
            return Err(e.into());
        }
        self.wake.notify_one();
        self.metrics.jobs_submitted.fetch_add(1, Ordering::Relaxed);
        tracing::info!(%id, priority = view.priority, "job queued");
        Ok(view)
    }

    /// Waits for room to parse `bytes` of scene JSON (see `parse_budget`).
    pub(super) async fn parse_permit(
        &self,
        bytes: usize,
    ) -> Result<tokio::sync::SemaphorePermit<'_>, ApiError> {
        let max_kib = (self.config.limits.max_parse_bytes / 1024).max(1);
        let kib = (bytes / 1024).clamp(1, max_kib);
        let kib = u32::try_from(kib).unwrap_or(u32::MAX);
        self.parse_budget
            .acquire_many(kib)
            .await
            .map_err(|_| shutting_down())
    }

    /// The latest frame of a job, in memory while it runs, from its file after.
    pub async fn latest_image(
        &self,
        id: Uuid,
        format: Format,
    ) -> Result<(Bytes, Option<(u64, u32)>), ApiError> {
        if let Some(live) = self.live(id) {
            let frame = live.frame.borrow().clone();
            if let Some(frame) = frame {
                let meta = Some((frame.seq, frame.spp));
                let bytes = match format {
                    Format::Png => frame.png.clone(),
                    Format::Exr => exr_of(frame).await?,
                };
                return Ok((bytes, meta));
            }
        }
        let v = self.view(id).await?;
        if v.has_image && v.status.is_terminal() {
            let key = format!("jobs/{id}/image.{}", format.ext());
            match self.store.get_file(&key).await? {
                Some(b) => return Ok((Bytes::from(b), None)),
                None => {
                    tracing::error!(%id, key, "the image file of a finished job is missing");
                }
            }
        }
        Err(ApiError::NotFound {
            code: "no_image",
            message: format!("job {id} has no frame yet (it is {})", v.status.as_str()),
        })
    }

    /// The series of a job: live while it runs, from its file after.
    pub async fn series_of(&self, view: &JobView) -> Result<Series, ApiError> {
        if let Some(live) = self.live(view.id) {
            return Ok(live.series());
        }
        Ok(worker::stored_series(self, view.id)
            .await?
            .unwrap_or_else(|| worker::empty_series(view)))
    }

    /// Whether the store takes writes now: a file written, synced and
    /// removed in the data folder and in its jobs folder, and a write
    /// transaction in the database. For `/healthz`.
    pub async fn store_writable(&self) -> Result<(), String> {
        // A farm's server keeps only uploaded assets in its data folder.
        let dirs = if self.store.is_farm() {
            vec![self.config.data_dir.clone()]
        } else {
            vec![
                self.config.data_dir.clone(),
                self.store.job_dir(Uuid::nil()).with_file_name(""),
            ]
        };
        tokio::task::spawn_blocking(move || {
            for d in dirs {
                let p = d.join(format!(".healthz-{}", Uuid::new_v4()));
                let r = super::worker::write_durable(&p, b"ok");
                let _ = std::fs::remove_file(&p);
                r.map_err(|e| format!("{} cannot be written: {e}", d.display()))?;
            }
            Ok::<(), String>(())
        })
        .await
        .map_err(|e| e.to_string())??;
        self.store
            .probe_write()
            .await
            .map_err(|e| format!("the job database cannot be written: {e:#}"))
    }

    /// The live entry of a job that has not ended (a job whose end is not
    /// yet recorded in the store stays in memory, ended, meanwhile).
    pub(super) fn unfinished(&self, id: Uuid) -> Option<Arc<Live>> {
        self.live(id)
            .filter(|l| !l.state.borrow().status.is_terminal())
    }
}
