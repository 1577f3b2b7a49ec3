//! Live streams: `multipart/x-mixed-replace` frames (an `<img src>` shows
//! them) and Server-Sent Events. Each client gets a small task that reads the
//! job's watch channels, so a slow client skips frames instead of queueing
//! them, and every stream ends when the job ends or the server stops.

use super::error::ApiError;
use super::http::{ApiQuery, Format, JobId};
use super::worker::exr_of;
use super::AppState;
use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{header, HeaderValue};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use futures::StreamExt;
use serde::Deserialize;
use std::convert::Infallible;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

pub const BOUNDARY: &str = "radiant-frame";

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs/{id}/frames", get(frames))
        .route("/v1/jobs/{id}/events", get(events))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FramesQuery {
    format: Option<String>,
}

/// One part: headers, the image, then at once the next boundary, so a
/// browser shows the frame without waiting for the next one.
fn part(format: Format, seq: Option<u64>, spp: Option<u32>, bytes: &Bytes) -> [Bytes; 3] {
    let mut head = format!(
        "Content-Type: {}\r\nContent-Length: {}\r\n",
        format.content_type(),
        bytes.len()
    );
    if let Some(seq) = seq {
        head.push_str(&format!("X-Frame-Seq: {seq}\r\n"));
    }
    if let Some(spp) = spp {
        head.push_str(&format!("X-Frame-Spp: {spp}\r\n"));
    }
    head.push_str("\r\n");
    [
        Bytes::from(head),
        bytes.clone(),
        Bytes::from(format!("\r\n--{BOUNDARY}\r\n")),
    ]
}

async fn frames(
    State(state): State<AppState>,
    JobId(id): JobId,
    ApiQuery(q): ApiQuery<FramesQuery>,
) -> Result<Response, ApiError> {
    let format = match q.format.as_deref() {
        None | Some("png") => Format::Png,
        Some("exr") => Format::Exr,
        Some(f) => {
            return Err(ApiError::BadRequest {
                code: "invalid_query",
                message: format!("unknown format {f:?}: expected png or exr"),
            })
        }
    };
    let (tx, rx) = mpsc::channel::<Bytes>(4);
    let start = Bytes::from(format!("--{BOUNDARY}\r\n"));
    match state.unfinished(id) {
        None => {
            // Finished: the final image, once.
            let (bytes, _) = state.latest_image(id, format).await?;
            state.metrics.frames_served.fetch_add(1, Ordering::Relaxed);
            let _ = tx.try_send(start);
            for b in part(format, None, None, &bytes) {
                let _ = tx.try_send(b);
            }
        }
        Some(live) => {
            let mut frames = live.frame.subscribe();
            let mut st = live.state.subscribe();
            drop(live);
            frames.mark_changed();
            let mut stop = state.shutdown.subscribe();
            let state = state.clone();
            tokio::spawn(async move {
                state.metrics.stream_clients.fetch_add(1, Ordering::Relaxed);
                let mut ended = false;
                if tx.send(start).await.is_ok() {
                    while !ended {
                        tokio::select! {
                            r = frames.changed() => if r.is_err() { break },
                            // The job ended: its final frame (published
                            // before the end), then the stream ends.
                            _ = st.wait_for(|v| v.status.is_terminal()) => {
                                ended = true;
                                if !frames.has_changed().unwrap_or(false) { break }
                            }
                            _ = stopped(&mut stop) => break,
                            _ = tx.closed() => break,
                        }
                        let frame = frames.borrow_and_update().clone();
                        let Some(frame) = frame else { continue };
                        let bytes = match format {
                            Format::Png => frame.png.clone(),
                            Format::Exr => match exr_of(frame.clone()).await {
                                Ok(b) => b,
                                Err(_) => break,
                            },
                        };
                        let mut ok = true;
                        for b in part(format, Some(frame.seq), Some(frame.spp), &bytes) {
                            if tx.send(b).await.is_err() {
                                ok = false;
                                break;
                            }
                        }
                        if !ok {
                            break;
                        }
                        state.metrics.frames_served.fetch_add(1, Ordering::Relaxed);
                    }
                }
                state.metrics.stream_clients.fetch_sub(1, Ordering::Relaxed);
            });
        }
    }
    let body = Body::from_stream(ReceiverStream::new(rx).map(Ok::<_, Infallible>));
    let mut resp = Response::new(body);
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("multipart/x-mixed-replace; boundary=radiant-frame"),
    );
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("no-cache, no-store"),
    );
    // Tell proxies (nginx) not to buffer the stream.
    h.insert("x-accel-buffering", HeaderValue::from_static("no"));
    Ok(resp)
}

fn event(name: &str, data: &impl serde::Serialize) -> Option<Event> {
    Event::default().event(name).json_data(data).ok()
}

async fn events(State(state): State<AppState>, JobId(id): JobId) -> Result<Response, ApiError> {
    let (tx, rx) = mpsc::channel::<Event>(16);
    match state.unfinished(id) {
        None => {
            let v = state.view(id).await?;
            if let Some(e) = event("status", &v) {
                let _ = tx.try_send(e);
            }
        }
        Some(live) => {
            let mut st = live.state.subscribe();
            let mut fr = live.frame.subscribe();
            drop(live);
            let mut stop = state.shutdown.subscribe();
            let state = state.clone();
            tokio::spawn(async move {
                state.metrics.stream_clients.fetch_add(1, Ordering::Relaxed);
                let first = st.borrow_and_update().clone();
                let mut last = first.status;
                let mut ended = last.is_terminal();
                let _ = fr.borrow_and_update();
                let mut frames_open = true;
                if let Some(e) = event("status", &first) {
                    let _ = tx.send(e).await;
                }
                let frame_event = |f: &super::worker::Frame| {
                    event(
                        "frame",
                        &serde_json::json!({
                            "seq": f.seq,
                            "spp": f.spp,
                            "png": format!("/v1/jobs/{id}/image.png"),
                            "exr": format!("/v1/jobs/{id}/image.exr"),
                        }),
                    )
                };
                while !ended {
                    tokio::select! {
                        r = st.changed() => {
                            if r.is_err() { break; }
                            let v = st.borrow_and_update().clone();
                            if v.status.is_terminal() && fr.has_changed().unwrap_or(false) {
                                // The final frame comes before the final status.
                                let f = fr.borrow_and_update().clone();
                                if let Some(e) = f.as_deref().and_then(frame_event) {
                                    let _ = tx.send(e).await;
                                }
                            }
                            let e = if v.status != last {
                                last = v.status;
                                ended = v.status.is_terminal();
                                event("status", &v)
                            } else {
                                event("progress", &serde_json::json!({
                                    "id": v.id,
                                    "status": v.status,
                                    "progress": v.progress,
                                    "error_estimate": v.error_estimate,
                                    "frames": v.frames,
                                }))
                            };
                            if let Some(e) = e {
                                if tx.send(e).await.is_err() { break; }
                            }
                        }
                        r = fr.changed(), if frames_open => {
                            if r.is_err() { frames_open = false; continue; }
                            let f = fr.borrow_and_update().clone();
                            if let Some(e) = f.as_deref().and_then(frame_event) {
                                if tx.send(e).await.is_err() { break; }
                            }
                        }
                        _ = stopped(&mut stop) => break,
                        _ = tx.closed() => break,
                    }
                }
                if !ended && !*stop.borrow() && !tx.is_closed() {
                    // The job left memory without us seeing its end (it was
                    // canceled while queued): the store has the final word.
                    if let Ok(v) = state.view(id).await {
                        if let Some(e) = event("status", &v) {
                            let _ = tx.send(e).await;
                        }
                    }
                }
                state.metrics.stream_clients.fetch_sub(1, Ordering::Relaxed);
            });
        }
    }
    let sse = Sse::new(ReceiverStream::new(rx).map(Ok::<_, Infallible>))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)));
    Ok(([("x-accel-buffering", "no")], sse).into_response())
}

/// Resolves once the server begins to stop (holds no borrow of the value).
async fn stopped(rx: &mut tokio::sync::watch::Receiver<bool>) {
    let _ = rx.wait_for(|s| *s).await;
}
