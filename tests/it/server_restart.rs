//! A real `radiant serve` killed with SIGKILL while it has completed,
//! running and queued jobs, then started again on the same data dir.

use crate::common::server::*;

use crate::common::process::{radiant, serve, Serve};
use serde_json::{json, Value};
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

fn spawn(dir: &Path) -> Serve {
    let mut cmd = radiant();
    cmd.args([
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--frame-interval-ms",
        "50",
        "--data-dir",
    ])
    .arg(dir)
    .stderr(Stdio::inherit());
    serve(cmd)
}

async fn job(client: &reqwest::Client, base: &str, id: &str) -> Value {
    client
        .get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn wait(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    for _ in 0..1500 {
        let v = job(client, base, id).await;
        if pred(&v) {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(40)).await;
    }
    panic!("job {id} never reached the expected state");
}

async fn submit(client: &reqwest::Client, base: &str, body: Value) -> String {
    let resp = client
        .post(format!("{base}/v1/jobs"))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 201);
    let v: Value = resp.json().await.unwrap();
    v["id"].as_str().unwrap().to_string()
}

async fn png(client: &reqwest::Client, base: &str, id: &str) -> Vec<u8> {
    let r = client
        .get(format!("{base}/v1/jobs/{id}/image.png"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "job {id} has its image");
    r.bytes().await.unwrap().to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_loses_nothing_and_leaves_nothing_running() {
    let dir = temp_dir("restart");
    let client = reqwest::Client::new();
    let server = spawn(&dir);
    let base = server.base.clone();
    let tiny = |seed: u64| json!({"scene": "cornell-box", "settings": {"spp": 8, "seed": seed, "resolution": [32, 32]}});

    let done = submit(&client, &base, tiny(1)).await;
    wait(&client, &base, &done, |v| v["status"] == "completed").await;
    let done_png = png(&client, &base, &done).await;
    // Runs for about 3 s of render time, each time it is started.
    let running = submit(
        &client,
        &base,
        json!({"scene": "cornell-box", "settings": {"spp": null, "time_limit_s": 3, "sampler": "independent", "resolution": [32, 32]}}),
    )
    .await;
    let queued: Vec<String> = {
        let mut v = Vec::new();
        for seed in 2..4 {
            v.push(submit(&client, &base, tiny(seed)).await);
        }
        v
    };
    wait(&client, &base, &running, |v| {
        v["status"] == "running" && v["frames"].as_u64() > Some(0)
    })
    .await;
    for id in &queued {
        assert_eq!(job(&client, &base, id).await["status"], "queued");
    }

    drop(server); // SIGKILL
    let server = spawn(&dir);
    let base = server.base.clone();

    // Right after the restart nothing is "running" from the old process: the
    // job is queued again or already running anew.
    let v = job(&client, &base, &running).await;
    assert!(
        v["status"] == "queued" || (v["status"] == "running" && v["attempts"] == 2),
        "{v}"
    );
    let v = job(&client, &base, &done).await;
    assert_eq!(v["status"], "completed");
    assert_eq!(
        png(&client, &base, &done).await,
        done_png,
        "the completed image survived"
    );

    let v = wait(&client, &base, &running, |v| v["status"] == "completed").await;
    assert_eq!(v["attempts"], 2, "started again after the crash");
    assert!(v["progress"]["spp"].as_u64().unwrap() > 0);
    for id in &queued {
        let v = wait(&client, &base, id, |v| v["status"] == "completed").await;
        assert_eq!(v["attempts"], 1);
        assert!(png(&client, &base, id).await.starts_with(PNG_MAGIC));
    }
    let list: Value = client
        .get(format!("{base}/v1/jobs?status=running"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["total"], 0);
    let all: Value = client
        .get(format!("{base}/v1/jobs"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(all["total"], 4);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
