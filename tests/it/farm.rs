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
    let server = serve_farm(
        &url,
        &temp_dir("farm-merge"),
        &["--no-render", "--keep-results"],
    );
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
    let server = serve_farm(
        &url,
        &temp_dir("farm-kill"),
        &["--no-render", "--keep-results"],
    );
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
        "SELECT (EXISTS (SELECT 1 FROM results) OR EXISTS (SELECT 1 FROM batches \
         WHERE status = 'merged')) AND EXISTS (SELECT 1 FROM batches \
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
    let mut server = serve_farm(&url, &dir, &["--no-render", "--keep-results"]);
    let _w = worker(&url, "w", &["--threads", "1", "--batch-spp", "8"]);
    let v = submit(&server.base, &cornell(96, 96)).await;
    let id = v["id"].as_str().unwrap().to_string();
    // Merged in the server's memory, not yet in `results`: the next
    // server reads the merged batches back.
    wait_db(
        &pool,
        "SELECT EXISTS (SELECT 1 FROM batches WHERE status = 'merged')",
        Duration::from_secs(60),
    )
    .await;
    server.child.0.kill().unwrap();
    let _ = server.child.0.wait();
    // The worker goes on meanwhile; its batches wait to be merged.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let server = serve_farm(&url, &dir, &["--no-render", "--keep-results"]);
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
    // Every new batch: its job, its worker and when, on the database's clock.
    sqlx::raw_sql(
        "CREATE TABLE claim_log (job_id TEXT, worker TEXT, at BIGINT); \
         CREATE FUNCTION log_claim() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN \
           INSERT INTO claim_log VALUES (NEW.job_id, NEW.worker, radiant_now_ms()); \
           RETURN NEW; END $$; \
         CREATE TRIGGER log_claim AFTER INSERT ON batches FOR EACH ROW EXECUTE FUNCTION log_claim();",
    )
    .execute(&pool)
    .await
    .unwrap();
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
    // Two urgent jobs wait for the busy workers, each a batch of seconds:
    // a worker freed by the cancel takes one, and cannot take both.
    let mut urgent = Vec::new();
    for _ in 0..2 {
        let mut body = cornell(2000, 64);
        body["priority"] = json!(5);
        urgent.push(
            submit(&server.base, &body).await["id"]
                .as_str()
                .unwrap()
                .to_string(),
        );
    }
    let canceled_at: i64 = sqlx::query_scalar("SELECT radiant_now_ms()")
        .fetch_one(&pool)
        .await
        .unwrap();
    for j in [big_id, other["id"].as_str().unwrap()] {
        let resp = reqwest::Client::new()
            .delete(format!("{}/v1/jobs/{j}", server.base))
            .send()
            .await
            .unwrap();
        assert!(resp.status() == 200 || resp.status() == 202);
    }
    // Only workers that stopped their 60000-sample batches can take them.
    wait_db(
        &pool,
        &format!(
            "SELECT COUNT(DISTINCT worker) = 2 FROM claim_log WHERE job_id IN ('{}', '{}')",
            urgent[0], urgent[1]
        ),
        Duration::from_secs(30),
    )
    .await;
    let taken: Vec<(String, i64)> = sqlx::query_as(
        "SELECT worker, MIN(at) FROM claim_log WHERE at >= $1 GROUP BY worker ORDER BY worker",
    )
    .bind(canceled_at)
    .fetch_all(&pool)
    .await
    .unwrap();
    eprintln!("from the cancel to each worker's next claim: {taken:?} − {canceled_at} ms");
    assert_eq!(taken.len(), 2, "{taken:?}");
    for (w, at) in &taken {
        // The cancel is announced (LISTEN/NOTIFY) and the render stops at
        // its next tile: the "within a second", on the database's
        // clock, from before the cancel was asked for to the next claim.
        assert!(
            at - canceled_at < 1000,
            "worker {w} took its next batch {} ms after the cancel",
            at - canceled_at
        );
    }
    let claimed: Vec<String> =
        sqlx::query_scalar("SELECT job_id FROM claim_log WHERE at >= $1 ORDER BY at")
            .bind(canceled_at)
            .fetch_all(&pool)
            .await
            .unwrap();
    assert!(
        claimed.iter().all(|j| urgent.contains(j)),
        "after the cancel the urgent jobs went first: {claimed:?}"
    );
    assert_eq!(job(&server.base, big_id).await["status"], "canceled");
    for j in &urgent {
        reqwest::Client::new()
            .delete(format!("{}/v1/jobs/{j}", server.base))
            .send()
            .await
            .unwrap();
    }
}

/// Holds the final image's write (`INSERT INTO files` of an `image.png`)
/// in the database while the test's `gate` table has a row: the test can
/// then take the database away exactly while the job is ending.
async fn gate_final_images(pool: &PgPool) {
    sqlx::raw_sql(
        "CREATE TABLE gate (x INT); INSERT INTO gate VALUES (1); \
         CREATE FUNCTION hold_images() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN \
           IF NEW.key LIKE 'jobs/%/image.png' THEN \
             WHILE EXISTS (SELECT 1 FROM gate) LOOP PERFORM pg_sleep(0.02); END LOOP; \
           END IF; RETURN NEW; END $$; \
         CREATE TRIGGER hold_images BEFORE INSERT ON files FOR EACH ROW EXECUTE FUNCTION hold_images();",
    )
    .execute(pool)
    .await
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: set RADIANT_TEST_DATABASE_URL (.ci/run does)"]
async fn postgres_away_mid_job_and_while_it_ends_fails_nothing() {
    use crate::common::proxy::{target, Proxy};
    let (url, pool) = fresh_database("away").await;
    // The server and the workers reach PostgreSQL through a proxy the
    // test can cut; the test itself reads it directly.
    let proxy = Proxy::start(target(&url)).await;
    let via = proxy.url(&url);
    let server = serve_farm(
        &via,
        &temp_dir("farm-away"),
        &["--no-render", "--keep-results"],
    );
    gate_final_images(&pool).await;
    let flags = ["--threads", "1", "--batch-spp", "2"];
    let _w: Vec<Reap> = (0..2)
        .map(|i| worker(&via, &format!("w{i}"), &flags))
        .collect();
    let v = submit(&server.base, &cornell(64, 128)).await;
    let id = v["id"].as_str().unwrap().to_string();
    // Away once while batches are being rendered and merged…
    wait_db(
        &pool,
        "SELECT EXISTS (SELECT 1 FROM batches WHERE status = 'merged')",
        Duration::from_secs(60),
    )
    .await;
    proxy.down();
    tokio::time::sleep(Duration::from_secs(3)).await;
    proxy.up();
    // …and once while the server writes the job's final image: every
    // connection cut (the one inside the write too), none let in for a
    // while.
    wait_db(
        &pool,
        "SELECT EXISTS (SELECT 1 FROM pg_stat_activity WHERE state = 'active' \
         AND query LIKE 'INSERT INTO files%')",
        Duration::from_secs(120),
    )
    .await;
    proxy.down();
    sqlx::query(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity \
         WHERE application_name = 'radiant' AND datname = current_database()",
    )
    .execute(&pool)
    .await
    .unwrap();
    sqlx::query("DELETE FROM gate")
        .execute(&pool)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(
        job(&server.base, &id).await["status"],
        "running",
        "not ended while its end could not be written"
    );
    proxy.up();
    let done = wait_status(&server.base, &id, "completed", Duration::from_secs(120)).await;
    assert_eq!(
        done["attempts"], 1,
        "the job went on, it did not start again"
    );
    assert!(done["error"].is_null(), "{done}");
    let (samples, _, sums) = results(&pool, &id).await;
    assert_eq!(samples, 64, "every sample once");
    assert_equals_single_process(&done, &sums);
    let png = reqwest::get(format!("{}/v1/jobs/{id}/image.png", server.base))
        .await
        .unwrap();
    assert_eq!(png.status(), 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL: set RADIANT_TEST_DATABASE_URL (.ci/run does)"]
async fn small_jobs_share_the_workers_with_a_huge_one_and_an_urgent_job_goes_next() {
    let (url, pool) = fresh_database("fair").await;
    let server = serve_farm(&url, &temp_dir("farm-fair"), &["--no-render"]);
    // Every new batch, in the order claimed.
    sqlx::raw_sql(
        "CREATE TABLE claim_log (id BIGINT GENERATED ALWAYS AS IDENTITY, job_id TEXT); \
         CREATE FUNCTION log_claim() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN \
           INSERT INTO claim_log (job_id) VALUES (NEW.job_id); RETURN NEW; END $$; \
         CREATE TRIGGER log_claim AFTER INSERT ON batches FOR EACH ROW EXECUTE FUNCTION log_claim();",
    )
    .execute(&pool)
    .await
    .unwrap();
    let flags = ["--threads", "1", "--batch-spp", "2"];
    let _w: Vec<Reap> = (0..2)
        .map(|i| worker(&url, &format!("w{i}"), &flags))
        .collect();
    let huge = submit(&server.base, &cornell(60000, 32)).await;
    let huge_id = huge["id"].as_str().unwrap().to_string();
    wait_db(
        &pool,
        &format!("SELECT COUNT(*) >= 4 FROM claim_log WHERE job_id = '{huge_id}'"),
        Duration::from_secs(60),
    )
    .await;
    let mut small = Vec::new();
    for _ in 0..4 {
        let v = submit(&server.base, &cornell(8, 32)).await;
        small.push(v["id"].as_str().unwrap().to_string());
    }
    for id in &small {
        wait_status(&server.base, id, "completed", Duration::from_secs(120)).await;
    }
    assert_eq!(
        job(&server.base, &huge_id).await["status"],
        "running",
        "the small jobs did not wait for the huge one"
    );
    // Without --keep-results a finished job leaves no rows behind.
    let left: i64 = sqlx::query_scalar(
        "SELECT (SELECT COUNT(*) FROM results WHERE job_id = ANY($1)) \
         + (SELECT COUNT(*) FROM batches WHERE job_id = ANY($1))",
    )
    .bind(&small)
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(left, 0, "finished jobs' results and batches are deleted");
    let log: Vec<(i64, String)> = sqlx::query_as("SELECT id, job_id FROM claim_log ORDER BY id")
        .fetch_all(&pool)
        .await
        .unwrap();
    let is_small = |j: &String| small.contains(j);
    let first = log.iter().position(|(_, j)| is_small(j)).unwrap();
    let last = log.iter().rposition(|(_, j)| is_small(j)).unwrap();
    let window = &log[first..=last];
    let huge_share = window.iter().filter(|(_, j)| *j == huge_id).count();
    eprintln!(
        "while the small jobs ran: {} claims, {huge_share} of them the huge job's",
        window.len()
    );
    assert!(
        huge_share >= 1,
        "the huge job kept a share of the workers: {window:?}"
    );
    // An urgent job: once its submission has returned, every claim is its
    // own, but for at most one per worker that was already claiming.
    let urgent = submit(
        &server.base,
        &json!({"scene": "cornell-box", "priority": 5,
            "settings": {"spp": 4, "resolution": [32, 32]}}),
    )
    .await;
    let urgent_id = urgent["id"].as_str().unwrap().to_string();
    let mark: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(id), 0) FROM claim_log")
        .fetch_one(&pool)
        .await
        .unwrap();
    wait_status(
        &server.base,
        &urgent_id,
        "completed",
        Duration::from_secs(60),
    )
    .await;
    let log: Vec<(i64, String)> = sqlx::query_as("SELECT id, job_id FROM claim_log ORDER BY id")
        .fetch_all(&pool)
        .await
        .unwrap();
    let first = log.iter().position(|(_, j)| *j == urgent_id).unwrap();
    let last = log.iter().rposition(|(_, j)| *j == urgent_id).unwrap();
    let others_first = log[..first].iter().filter(|(id, _)| *id > mark).count();
    assert!(
        others_first <= 2,
        "after the urgent job's submission, {others_first} other claims came before its first: {log:?}"
    );
    let others_between = log[first..=last]
        .iter()
        .filter(|(_, j)| *j != urgent_id)
        .count();
    assert!(
        others_between <= 2,
        "{others_between} other claims while the urgent job had batches left: {log:?}"
    );
    assert_eq!(job(&server.base, &huge_id).await["status"], "running");
}
