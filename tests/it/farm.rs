//! One job across many processes on PostgreSQL: `radiant serve --database`
//! and `radiant worker`s, real processes on a real database. The merged
//! film (the `results` row, f64 sums) must be the one-process render's to
//! 1e-12 relative per pixel — with several workers, with a worker killed
//! with SIGKILL mid-batch, and across a server killed and started again.
//!
//! They need `RADIANT_TEST_DATABASE_URL` (`.ci/run` starts a throwaway
//! PostgreSQL and sets it); without it they are ignored, and with
//! `--include-ignored` they fail rather than pass.

use crate::common::process::{serve_farm, worker, Reap};
use crate::common::server::{fresh_database, temp_dir};
use radiant::render::{self, PassOptions, Settings};
use serde_json::{json, Value};
use sqlx::PgPool;
use std::time::{Duration, Instant};

async fn submit(base: &str, body: &Value) -> Value {
    let resp = reqwest::Client::new()
        .post(format!("{base}/v1/jobs"))
        .json(body)
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 201, "submit");
    resp.json().await.unwrap()
}

async fn job(base: &str, id: &str) -> Value {
    reqwest::get(format!("{base}/v1/jobs/{id}"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn wait_status(base: &str, id: &str, status: &str, within: Duration) -> Value {
    let t0 = Instant::now();
    loop {
        let v = job(base, id).await;
        if v["status"] == status {
            return v;
        }
        assert!(
            !v["status"]
                .as_str()
                .is_some_and(|s| s != "queued" && s != "running"),
            "job ended otherwise: {v}"
        );
        assert!(
            t0.elapsed() < within,
            "job {id} not {status} after {within:?}: {v}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits until `sql` (one boolean) holds.
async fn wait_db(pool: &PgPool, sql: &str, within: Duration) {
    let t0 = Instant::now();
    loop {
        let ok: Option<bool> = sqlx::query_scalar(sql).fetch_one(pool).await.unwrap();
        if ok == Some(true) {
            return;
        }
        assert!(t0.elapsed() < within, "never true: {sql}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The job's merged sums and counts, as stored.
async fn results(pool: &PgPool, id: &str) -> (i64, i64, Vec<u8>) {
    sqlx::query_as("SELECT samples, reclaims, sums FROM results WHERE job_id = $1")
        .bind(id)
        .fetch_one(pool)
        .await
        .expect("the job has merged results")
}

/// The merged sums equal the one-process render of the same job, per
/// pixel and channel, sum and sum of squares, to 1e-12 relative.
fn assert_equals_single_process(job: &Value, sums: &[u8]) {
    let settings: Settings = serde_json::from_value(job["settings"].clone()).unwrap();
    let text = radiant::scene::bundled("cornell-box").unwrap();
    let scene = radiant::scene::load_str(text, &Default::default()).unwrap();
    let one = render::render(
        &scene,
        &settings,
        &PassOptions::default(),
        &mut render::NoObserver,
    );
    let pixels = &one.film.pixels;
    assert_eq!(sums.len(), pixels.len() * 48, "48 bytes a pixel");
    let mut worst = 0.0f64;
    for (i, (p, b)) in pixels.iter().zip(sums.chunks_exact(48)).enumerate() {
        let v: Vec<f64> = b
            .chunks_exact(8)
            .map(|x| f64::from_le_bytes(x.try_into().unwrap()))
            .collect();
        for k in 0..3 {
            for (got, want) in [(v[k], p.sum[k]), (v[3 + k], p.sum2[k])] {
                let rel = (got - want).abs() / want.abs().max(1e-300);
                worst = worst.max(if got == want { 0.0 } else { rel });
                assert!(
                    got == want || rel <= 1e-12,
                    "pixel {i} channel {k}: merged {got} vs one process {want}"
                );
            }
        }
    }
    eprintln!("merged film vs one process: worst relative difference {worst:e}");
}

fn cornell(spp: u32, size: u32) -> Value {
    json!({"scene": "cornell-box", "settings": {"spp": spp, "sampler": "sobol", "seed": 7,
        "resolution": [size, size]}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: set RADIANT_TEST_DATABASE_URL (.ci/run does)"]
async fn three_workers_merge_to_the_one_process_render() {
    let (url, pool) = fresh_database("merge").await;
    let server = serve_farm(&url, &temp_dir("farm-merge"), &["--no-render"]);
    let flags = ["--threads", "1", "--batch-spp", "3"];
    let _workers: Vec<Reap> = (0..3)
        .map(|i| worker(&url, &format!("w{i}"), &flags))
        .collect();
    let v = submit(&server.base, &cornell(24, 32)).await;
    let id = v["id"].as_str().unwrap();
    let done = wait_status(&server.base, id, "completed", Duration::from_secs(120)).await;
    assert_eq!(done["progress"]["spp"], 24);
    let (samples, reclaims, sums) = results(&pool, id).await;
    assert_eq!((samples, reclaims), (24, 0));
    let left: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM batches WHERE job_id = $1")
        .bind(id)
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(left, 0, "a finished job's batches are gone");
    assert_equals_single_process(&done, &sums);
    let png = reqwest::get(format!("{}/v1/jobs/{id}/image.png", server.base))
        .await
        .unwrap();
    assert_eq!(png.status(), 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: set RADIANT_TEST_DATABASE_URL (.ci/run does)"]
async fn a_worker_killed_mid_batch_loses_only_that_batch() {
    let (url, pool) = fresh_database("kill").await;
    let server = serve_farm(&url, &temp_dir("farm-kill"), &["--no-render"]);
    // Batches of about a second; a dead worker's lease runs out after one.
    let flags = ["--threads", "1", "--batch-spp", "16", "--lease-s", "1"];
    let mut victim = worker(&url, "victim", &flags);
    let _other = worker(&url, "other", &flags);
    let v = submit(&server.base, &cornell(128, 96)).await;
    let id = v["id"].as_str().unwrap();
    // SIGKILL while the victim renders a batch it claimed (and after a
    // first batch is merged, so the kill lands in the middle of the job).
    wait_db(
        &pool,
        "SELECT EXISTS (SELECT 1 FROM results) AND EXISTS (SELECT 1 FROM batches \
         WHERE worker = 'victim' AND status = 'claimed')",
        Duration::from_secs(60),
    )
    .await;
    victim.0.kill().unwrap();
    let _ = victim.0.wait();
    let done = wait_status(&server.base, id, "completed", Duration::from_secs(180)).await;
    let (samples, reclaims, sums) = results(&pool, id).await;
    assert_eq!(samples, 128, "every sample once");
    assert!(
        reclaims >= 1,
        "the killed worker's batch was rendered again"
    );
    assert_equals_single_process(&done, &sums);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: set RADIANT_TEST_DATABASE_URL (.ci/run does)"]
async fn a_server_killed_and_started_again_loses_nothing() {
    let (url, pool) = fresh_database("restart").await;
    let dir = temp_dir("farm-restart");
    let mut server = serve_farm(&url, &dir, &["--no-render"]);
    let _w = worker(&url, "w", &["--threads", "1", "--batch-spp", "8"]);
    let v = submit(&server.base, &cornell(96, 96)).await;
    let id = v["id"].as_str().unwrap().to_string();
    wait_db(
        &pool,
        "SELECT COALESCE((SELECT samples > 0 FROM results), false)",
        Duration::from_secs(60),
    )
    .await;
    server.child.0.kill().unwrap();
    let _ = server.child.0.wait();
    // The worker goes on meanwhile; its batches wait to be merged.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let server = serve_farm(&url, &dir, &["--no-render"]);
    let done = wait_status(&server.base, &id, "completed", Duration::from_secs(180)).await;
    assert_eq!(
        done["attempts"], 1,
        "the job went on, it did not start again"
    );
    let (samples, _, sums) = results(&pool, &id).await;
    assert_eq!(samples, 96);
    assert_equals_single_process(&done, &sums);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: set RADIANT_TEST_DATABASE_URL (.ci/run does)"]
async fn cancel_stops_every_workers_batch_and_an_urgent_job_goes_first() {
    let (url, pool) = fresh_database("cancel").await;
    let server = serve_farm(&url, &temp_dir("farm-cancel"), &["--no-render"]);
    // Batches far longer than the test: only a cancel frees the workers.
    let flags = ["--threads", "1", "--batch-spp", "60000", "--lease-s", "30"];
    let _a = worker(&url, "a", &flags);
    let _b = worker(&url, "b", &flags);
    let big = submit(&server.base, &cornell(60000, 64)).await;
    let big_id = big["id"].as_str().unwrap();
    // A second huge job of the same priority: each worker gets one job
    // (fewest batches in flight first).
    let other = submit(&server.base, &cornell(60000, 64)).await;
    wait_db(
        &pool,
        "SELECT COUNT(DISTINCT job_id) = 2 FROM batches WHERE status = 'claimed'",
        Duration::from_secs(30),
    )
    .await;
    for j in [big_id, other["id"].as_str().unwrap()] {
        let resp = reqwest::Client::new()
            .delete(format!("{}/v1/jobs/{j}", server.base))
            .send()
            .await
            .unwrap();
        assert!(resp.status() == 200 || resp.status() == 202);
    }
    let t0 = Instant::now();
    // Only workers that stopped their 60000-sample batches can render it.
    let small = submit(
        &server.base,
        &json!({"scene": "cornell-box", "priority": 5,
            "settings": {"spp": 2, "resolution": [16, 16]}}),
    )
    .await;
    let small_id = small["id"].as_str().unwrap();
    wait_status(&server.base, small_id, "completed", Duration::from_secs(30)).await;
    eprintln!("cancel to the next job completed: {:?}", t0.elapsed());
    assert_eq!(job(&server.base, big_id).await["status"], "canceled");
}
