//! The streams over a real socket, read by a real HTTP client (reqwest).

use crate::common::server::*;

use futures::StreamExt;
use serde_json::{json, Value};
use std::net::SocketAddr;

async fn serve(state: radiant::server::AppState) -> (SocketAddr, tokio::task::JoinHandle<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = radiant::server::app(state.clone());
    let handle = tokio::spawn(async move {
        let mut stop = state.shutdown_signal();
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = stop.wait_for(|s| *s).await;
            })
            .await
            .unwrap();
    });
    (addr, handle)
}

/// Server-Sent Events of a body: (event, data) pairs.
fn parse_sse(text: &str) -> Vec<(String, Value)> {
    text.split("\n\n")
        .filter_map(|block| {
            let mut name = None;
            let mut data = String::new();
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event: ") {
                    name = Some(v.to_string());
                } else if let Some(v) = line.strip_prefix("data: ") {
                    data.push_str(v);
                }
            }
            Some((name?, serde_json::from_str(&data).ok()?))
        })
        .collect()
}

/// Parts of a multipart/x-mixed-replace body: (headers, bytes).
fn parse_parts(body: &[u8], boundary: &str) -> Vec<(String, Vec<u8>)> {
    let delim = format!("--{boundary}\r\n");
    assert!(
        body.starts_with(delim.as_bytes()),
        "the stream opens with a boundary"
    );
    let mut rest = &body[delim.len()..];
    let mut parts = Vec::new();
    while !rest.is_empty() {
        let end = rest
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .expect("part headers");
        let head = String::from_utf8(rest[..end].to_vec()).unwrap();
        let len: usize = head
            .lines()
            .find_map(|l| l.strip_prefix("Content-Length: "))
            .expect("Content-Length")
            .parse()
            .unwrap();
        let data = rest[end + 4..end + 4 + len].to_vec();
        rest = &rest[end + 4 + len..];
        let after = format!("\r\n{delim}");
        assert!(
            rest.starts_with(after.as_bytes()),
            "each frame is followed at once by the boundary"
        );
        rest = &rest[after.len()..];
        parts.push((head, data));
    }
    parts
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_and_frames_follow_a_job_to_its_end() {
    let (state, _) = start(config("socket-streams")).await;
    let spec = spec();
    let (addr, server) = serve(state.clone()).await;
    let base = format!("http://{addr}");
    let client = reqwest::Client::new();
    let body = json!({"scene": "cornell-box", "settings": {"spp": 256, "resolution": [32, 32]}});
    let resp = client
        .post(format!("{base}/v1/jobs"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 201);
    let location = resp.headers()["location"].to_str().unwrap().to_string();
    let job: Value = resp.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/jobs/{id}"));

    let events = client.get(format!("{base}/v1/jobs/{id}/events")).send();
    let frames = client.get(format!("{base}/v1/jobs/{id}/frames")).send();
    let (events, frames) = tokio::join!(events, frames);
    let (events, frames) = (events.unwrap(), frames.unwrap());
    assert_eq!(events.headers()["content-type"], "text/event-stream");
    assert_eq!(
        frames.headers()["content-type"],
        "multipart/x-mixed-replace; boundary=radiant-frame"
    );
    let (events, frames) = tokio::join!(events.text(), frames.bytes());
    let events = parse_sse(&events.unwrap());
    let frames = frames.unwrap();

    let (first, last) = (&events[0], events.last().unwrap());
    assert_eq!(first.0, "status");
    check_schema(&spec, "Job", &first.1);
    assert_eq!(last.0, "status", "the stream ends with the final status");
    assert_eq!(last.1["status"], "completed");
    check_schema(&spec, "Job", &last.1);
    let progress: Vec<&Value> = events
        .iter()
        .filter(|e| e.0 == "progress")
        .map(|e| &e.1)
        .collect();
    assert!(!progress.is_empty(), "progress events");
    for p in &progress {
        check_schema(&spec, "ProgressEvent", p);
    }
    let spps: Vec<u64> = progress
        .iter()
        .map(|p| p["progress"]["spp"].as_u64().unwrap())
        .collect();
    assert!(
        spps.windows(2).all(|w| w[0] <= w[1]),
        "spp only grows: {spps:?}"
    );
    let notices: Vec<&Value> = events
        .iter()
        .filter(|e| e.0 == "frame")
        .map(|e| &e.1)
        .collect();
    assert!(!notices.is_empty(), "frame notices");
    for n in &notices {
        check_schema(&spec, "FrameEvent", n);
    }
    assert_eq!(
        notices.last().unwrap()["spp"],
        256,
        "the final frame is announced"
    );

    let parts = parse_parts(&frames, "radiant-frame");
    assert!(!parts.is_empty());
    for (head, data) in &parts {
        assert!(head.contains("Content-Type: image/png"));
        assert!(data.starts_with(PNG_MAGIC));
    }
    let (head, data) = parts.last().unwrap();
    assert!(head.contains("X-Frame-Spp: 256"), "{head}");
    let png = client
        .get(format!("{base}/v1/jobs/{id}/image.png"))
        .send()
        .await
        .unwrap();
    assert_eq!(
        png.bytes().await.unwrap().as_ref(),
        data.as_slice(),
        "the last frame is the final image"
    );

    // EXR frames of a finished job: the final image.
    let exr = client
        .get(format!("{base}/v1/jobs/{id}/frames?format=exr"))
        .send()
        .await
        .unwrap();
    let exr = exr.bytes().await.unwrap();
    let parts = parse_parts(&exr, "radiant-frame");
    assert_eq!(parts.len(), 1);
    assert!(parts[0].1.starts_with(EXR_MAGIC));

    let m = client
        .get(format!("{base}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(m.contains("radiant_frames_served_total"), "{m}");
    state.begin_shutdown();
    server.await.unwrap();
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_ends_open_streams_and_requeues_the_running_job() {
    let c = config("socket-shutdown");
    let dir = c.data_dir.clone();
    let (state, _) = start(c).await;
    let (addr, server) = serve(state.clone()).await;
    let base = format!("http://{addr}");
    let client = reqwest::Client::new();
    let job: Value = client
        .post(format!("{base}/v1/jobs"))
        .json(&long())
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    let frames = client
        .get(format!("{base}/v1/jobs/{id}/frames?format=exr"))
        .send()
        .await
        .unwrap();
    let events = client
        .get(format!("{base}/v1/jobs/{id}/events"))
        .send()
        .await
        .unwrap();
    let mut frames = frames.bytes_stream();
    // Wait for real EXR data to flow, then stop the server.
    let mut got = Vec::new();
    while !got.windows(4).any(|w| w == EXR_MAGIC) {
        got.extend_from_slice(&frames.next().await.unwrap().unwrap());
    }
    state.begin_shutdown();
    // Both streams end (a hang here fails the test by its harness timeout).
    while let Some(chunk) = frames.next().await {
        chunk.unwrap();
    }
    let text = events.text().await.unwrap();
    assert!(text.contains("event: status"), "{text}");
    server.await.unwrap();
    state.shutdown().await;

    // The store says the job will run again, not that it is running.
    let (state, router) = {
        let mut c = radiant::server::Config::new(dir);
        c.concurrency = 0;
        start(c).await
    };
    let (_, v) = get_json(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(v["status"], "queued", "{v}");
    state.shutdown().await;
}
