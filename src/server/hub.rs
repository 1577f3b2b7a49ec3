//! `GET /v1/events`: one Server-Sent Events stream with every job's status
//! and progress, so a dashboard follows all jobs over one connection (a
//! browser opens at most six per host over HTTP/1.1).
//!
//! Each unfinished job's state channel gets a small follower task that
//! publishes its changes, serialized once, on a broadcast channel; each
//! client reads that channel. The stream opens with a `snapshot` of the
//! unfinished jobs; a client too slow to keep up gets a `lagged` event and
//! should fetch `GET /v1/jobs` again.

use super::model::{JobView, Status};
use super::worker::Live;
use super::AppState;
use axum::extract::State;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use futures::StreamExt;
use std::convert::Infallible;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;

/// One event as sent: its name and its JSON.
#[derive(Clone, Debug)]
pub struct Note {
    pub event: &'static str,
    pub data: Arc<str>,
}

/// Progress of one job at most this often (a status change is never
/// dropped: the follower always sends the latest state).
const PROGRESS_INTERVAL: Duration = Duration::from_millis(100);
/// Events buffered for slow clients before they get `lagged`.
pub const CAPACITY: usize = 1024;

fn note(event: &'static str, data: &impl serde::Serialize) -> Option<Note> {
    serde_json::to_string(data).ok().map(|s| Note {
        event,
        data: s.into(),
    })
}

fn progress(v: &JobView) -> Option<Note> {
    note(
        "progress",
        &serde_json::json!({
            "id": v.id,
            "status": v.status,
            "progress": v.progress,
            "error_estimate": v.error_estimate,
            "frames": v.frames,
        }),
    )
}

pub fn router() -> Router<AppState> {
    Router::new().route("/v1/events", get(events))
}

/// Publishes a live job's changes until it finishes or leaves memory.
pub fn follow(tx: broadcast::Sender<Note>, live: &Live) {
    let mut rx = live.state.subscribe();
    tokio::spawn(async move {
        let first = rx.borrow_and_update().clone();
        let mut last: Status = first.status;
        if let Some(n) = note("status", &first) {
            let _ = tx.send(n);
        }
        while !last.is_terminal() {
            if rx.changed().await.is_err() {
                break;
            }
            let v = rx.borrow_and_update().clone();
            let n = if v.status != last {
                last = v.status;
                note("status", &v)
            } else {
                progress(&v)
            };
            if let Some(n) = n {
                // No receivers is fine: nobody is watching.
                let _ = tx.send(n);
            }
            tokio::time::sleep(PROGRESS_INTERVAL).await;
        }
    });
}

/// `GET /v1/events`.
async fn events(State(state): State<AppState>) -> Response {
    // Subscribe before the snapshot, so no change falls in between.
    let mut sub = state.hub.subscribe();
    let mut jobs: Vec<JobView> = state
        .live
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .values()
        .map(|l| l.state.borrow().clone())
        .filter(|v| !v.status.is_terminal())
        .collect();
    jobs.sort_by(|a, b| b.created_at.cmp(&a.created_at));
    let (tx, rx) = mpsc::channel::<Event>(64);
    let mut stop = state.shutdown.subscribe();
    let st = state.clone();
    tokio::spawn(async move {
        st.metrics.stream_clients.fetch_add(1, Ordering::Relaxed);
        let snapshot = Event::default()
            .event("snapshot")
            .json_data(serde_json::json!({ "jobs": jobs }));
        if let Ok(e) = snapshot {
            let _ = tx.send(e).await;
        }
        loop {
            let e = tokio::select! {
                r = sub.recv() => match r {
                    Ok(n) => Event::default().event(n.event).data(&*n.data),
                    Err(broadcast::error::RecvError::Lagged(missed)) => {
                        match Event::default().event("lagged").json_data(serde_json::json!({"missed": missed})) {
                            Ok(e) => e,
                            Err(_) => continue,
                        }
                    }
                    Err(broadcast::error::RecvError::Closed) => break,
                },
                _ = async { let _ = stop.wait_for(|s| *s).await; } => break,
                _ = tx.closed() => break,
            };
            if tx.send(e).await.is_err() {
                break;
            }
        }
        st.metrics.stream_clients.fetch_sub(1, Ordering::Relaxed);
    });
    let sse = Sse::new(ReceiverStream::new(rx).map(Ok::<_, Infallible>))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)));
    ([("x-accel-buffering", "no")], sse).into_response()
}
