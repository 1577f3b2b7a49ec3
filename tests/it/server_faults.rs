//! A job's state is the truth whatever happens around it (issue 15, points
//! 2, 3 and 7): a stopped time-limited job is canceled or requeued, never
//! `completed`; a data folder that turns read-only or full fails the jobs
//! it cannot keep (never a `completed` without its image), leaves none
//! stuck and turns `/healthz` to 503; and a big inline mesh does not keep
//! its memory after the job.

use crate::common::http::{authority, send};
use crate::common::process::{radiant, radiant_at, serve, Serve};
use crate::common::server::*;
use axum::http::StatusCode;
use radiant::server::Config;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

// ---------------------------------------------------------------- stops

/// A job with no sample count that renders until its time limit.
fn timed() -> Value {
    json!({"scene": "cornell-box", "settings": {"spp": null, "time_limit_s": 30, "resolution": [8, 8]}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_time_limited_job_is_canceled_or_requeued_not_completed() {
    let c = config("fault-stop");
    let dir = c.data_dir.clone();
    let (state, router) = start(c).await;
    let (s, job) = post_json(&router, &timed()).await;
    assert_eq!(s, StatusCode::CREATED, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    wait_job(&router, &id, |v| {
        v["status"] == "running" && v["frames"].as_u64() > Some(0)
    })
    .await;
    let (s, v) = delete(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["status"], "canceled", "{v}");
    let f = v["progress"]["fraction"].as_f64().unwrap();
    assert!(f < 0.5, "a 30 s job stopped at once is not {f} done: {v}");
    assert!(
        v["progress"]["eta_s"].is_null(),
        "a canceled job has no ETA: {v}"
    );
    let (_, stored) = get_json(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(stored["status"], "canceled");
    assert!(stored["progress"]["eta_s"].is_null(), "{stored}");

    // Stopped by a shutdown (SIGTERM): queued again for the next start.
    let (_, job) = post_json(&router, &timed()).await;
    let id = job["id"].as_str().unwrap().to_string();
    wait_job(&router, &id, |v| {
        v["status"] == "running" && v["frames"].as_u64() > Some(0)
    })
    .await;
    state.shutdown().await;
    drop(router);
    let mut c = Config::new(&dir);
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let (_, v) = get_json(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(v["status"], "queued", "{v}");
    state.shutdown().await;
}

// ------------------------------------------------------- storage faults

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// A folder for a test that `nobody` can reach: under /tmp when the test
/// runs as root (TMPDIR, like the checkout, may be closed to others).
fn open_dir(tag: &str) -> PathBuf {
    if !is_root() {
        return temp_dir(tag);
    }
    let dir = Path::new("/tmp").join(format!("radiant-{tag}-{}", uuid::Uuid::new_v4()));
    std::fs::create_dir_all(&dir).unwrap();
    chmod(&dir, 0o755);
    dir
}

/// `radiant serve` on `dir`; as root, as the user `nobody` (65534), so
/// that file permissions bind it (from a copy of the binary that `nobody`
/// may run, wherever the checkout is).
fn spawn_unprivileged(dir: &Path) -> Serve {
    use std::os::unix::process::CommandExt;
    let mut cmd = if is_root() {
        let bin = open_dir("fault-bin").join("radiant");
        std::fs::copy(env!("CARGO_BIN_EXE_radiant"), &bin).unwrap();
        chmod(&bin, 0o755);
        radiant_at(&bin)
    } else {
        radiant()
    };
    cmd.args([
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--frame-interval-ms",
        "50",
    ])
    .arg("--data-dir")
    .arg(dir)
    .stderr(Stdio::null());
    if is_root() {
        std::os::unix::fs::chown(dir, Some(65534), Some(65534)).unwrap();
        cmd.uid(65534).gid(65534);
    }
    serve(cmd)
}

fn chmod(p: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

struct Client {
    addr: String,
}

impl Client {
    fn get(&self, uri: &str) -> (u16, Value) {
        let a = send(
            &self.addr,
            &format!("GET {uri} HTTP/1.1\r\nHost: 127.0.0.1"),
            b"",
        );
        let v = serde_json::from_slice(&a.body).unwrap_or(Value::Null);
        (a.status, v)
    }
    fn post(&self, uri: &str, body: &Value) -> (u16, Value) {
        let a = send(
            &self.addr,
            &format!("POST {uri} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json"),
            body.to_string().as_bytes(),
        );
        let v = serde_json::from_slice(&a.body).unwrap_or(Value::Null);
        (a.status, v)
    }
    fn delete(&self, uri: &str) -> (u16, Value) {
        let a = send(
            &self.addr,
            &format!("DELETE {uri} HTTP/1.1\r\nHost: 127.0.0.1"),
            b"",
        );
        (
            a.status,
            serde_json::from_slice(&a.body).unwrap_or(Value::Null),
        )
    }
    /// Polls a job until it has ended (a hang guard, not a timing test).
    fn ended(&self, id: &str) -> Value {
        for _ in 0..1200 {
            let (s, v) = self.get(&format!("/v1/jobs/{id}"));
            assert_eq!(s, 200, "{v}");
            if ["completed", "failed", "canceled"].contains(&v["status"].as_str().unwrap_or("")) {
                return v;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("job {id} never ended: stuck");
    }
    /// The events stream of an ended job answers and closes.
    fn events_end(&self, id: &str) {
        let a = send(
            &self.addr,
            &format!("GET /v1/jobs/{id}/events HTTP/1.1\r\nHost: 127.0.0.1"),
            b"",
        );
        assert_eq!(a.status, 200);
        assert!(String::from_utf8_lossy(&a.body).contains("event: status"));
    }
    fn running(&self) -> u64 {
        self.get("/v1/jobs?status=running").1["total"]
            .as_u64()
            .unwrap()
    }
}

fn tiny_job() -> Value {
    json!({"scene": "cornell-box", "settings": {"spp": 2, "resolution": [8, 8]}})
}

/// Checks the truth of a job that ran while the store could not be
/// written: failed for the image it could not keep, not stuck.
fn failed_for_storage(c: &Client, id: &str) {
    let v = c.ended(id);
    assert_eq!(
        v["status"], "failed",
        "a job without its image is not completed: {v}"
    );
    assert_eq!(v["error"]["code"], "storage_unavailable", "{v}");
    assert_eq!(v["has_image"], false, "{v}");
    c.events_end(id);
    let (s, e) = c.delete(&format!("/v1/jobs/{id}"));
    assert_eq!(s, 409, "{e}");
    assert_eq!(e["error"]["code"], "not_cancelable");
}

#[test]
fn a_read_only_data_dir_fails_jobs_and_health_instead_of_lying() {
    let dir = open_dir("fault-ro");
    let server = spawn_unprivileged(&dir);
    let c = Client {
        addr: authority(&server.base),
    };
    let (s, job) = c.post("/v1/jobs", &tiny_job());
    assert_eq!(s, 201, "{job}");
    assert_eq!(c.ended(job["id"].as_str().unwrap())["status"], "completed");
    assert_eq!(c.get("/healthz").0, 200);

    // The folders turn read-only under the running server.
    chmod(&dir.join("jobs"), 0o555);
    chmod(&dir, 0o555);
    let (s, h) = c.get("/healthz");
    assert_eq!(s, 503, "{h}");
    assert_eq!(h["status"], "store_unwritable", "{h}");
    for _ in 0..3 {
        let (s, job) = c.post("/v1/jobs", &tiny_job());
        if s == 201 {
            failed_for_storage(&c, job["id"].as_str().unwrap());
        } else {
            // The database may refuse the job itself: a 503, never a 500.
            assert_eq!(s, 503, "{job}");
            assert_eq!(job["error"]["code"], "storage_unavailable", "{job}");
        }
    }
    assert_eq!(c.running(), 0, "no job is left running");

    // Writable again: healthy, and jobs complete.
    chmod(&dir, 0o755);
    chmod(&dir.join("jobs"), 0o755);
    assert_eq!(c.get("/healthz").0, 200);
    let (_, job) = c.post("/v1/jobs", &tiny_job());
    let v = c.ended(job["id"].as_str().unwrap());
    assert_eq!(v["status"], "completed", "{v}");
    assert_eq!(v["has_image"], true);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small tmpfs, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(size: &str) -> Tmpfs {
        let dir = open_dir("fault-full-mnt");
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output()
            .expect("mount runs");
        assert!(
            out.status.success(),
            "this test needs to mount a tmpfs (root, CAP_SYS_ADMIN): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Tmpfs(dir)
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Fills the file system of `dir` to the last byte; returns the filler.
fn fill(dir: &Path) -> PathBuf {
    use std::io::Write;
    let p = dir.join("filler");
    let mut f = std::fs::File::create(&p).unwrap();
    let block = vec![0u8; 64 * 1024];
    while f.write_all(&block).is_ok() {}
    let one = [0u8; 1];
    while f.write_all(&one).is_ok() {}
    let _ = f.sync_all();
    p
}

#[test]
#[ignore = "mounts a tmpfs: needs root (CAP_SYS_ADMIN); .ci/run runs it with --include-ignored"]
fn a_full_disk_fails_jobs_and_health_and_recovers() {
    let fs = Tmpfs::mount("16m");
    let dir = fs.0.join("data");
    std::fs::create_dir_all(&dir).unwrap();
    let server = spawn_unprivileged(&dir);
    let c = Client {
        addr: authority(&server.base),
    };
    let (_, job) = c.post("/v1/jobs", &tiny_job());
    assert_eq!(c.ended(job["id"].as_str().unwrap())["status"], "completed");
    // A job is running when the disk fills up.
    let (s, long) = c.post(
        "/v1/jobs",
        &json!({"scene": "cornell-box", "settings": {"spp": null, "time_limit_s": 2, "resolution": [64, 64]}}),
    );
    assert_eq!(s, 201, "{long}");
    let long = long["id"].as_str().unwrap().to_string();
    let filler = fill(&fs.0);
    let (s, h) = c.get("/healthz");
    assert_eq!(s, 503, "{h}");
    failed_for_storage(&c, &long);
    let (s, job) = c.post("/v1/jobs", &tiny_job());
    if s == 201 {
        failed_for_storage(&c, job["id"].as_str().unwrap());
    } else {
        assert_eq!(s, 503, "{job}");
        assert_eq!(job["error"]["code"], "storage_unavailable", "{job}");
    }
    // Room again: healthy, the end of every job is recorded (none is left
    // running in the store), and new jobs complete.
    std::fs::remove_file(filler).unwrap();
    assert_eq!(c.get("/healthz").0, 200);
    for _ in 0..200 {
        if c.running() == 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(c.running(), 0, "the failed jobs' ends reached the store");
    let (_, job) = c.post("/v1/jobs", &tiny_job());
    assert_eq!(c.ended(job["id"].as_str().unwrap())["status"], "completed");
    // No half-written file was left under a final name.
    for e in std::fs::read_dir(dir.join("jobs")).unwrap().flatten() {
        for f in std::fs::read_dir(e.path()).unwrap().flatten() {
            let name = f.file_name().to_string_lossy().to_string();
            assert!(!name.ends_with(".tmp"), "a temporary file was left: {name}");
            if name == "image.png" {
                let b = std::fs::read(f.path()).unwrap();
                assert!(
                    b.starts_with(PNG_MAGIC),
                    "a half PNG: {}",
                    f.path().display()
                );
            }
        }
    }
    drop(server);
}

// --------------------------------------------------------------- memory

/// A flat grid of `n` × `n` quads as an inline mesh scene.
fn grid_scene(n: usize) -> String {
    use std::fmt::Write;
    let mut s = String::from(
        r#"{"scene": {"camera": {"type": "perspective", "from": [0.5, 0.5, 2], "to": [0.5, 0.5, 0], "fov": 40, "resolution": [16, 16]}, "lights": [{"type": "environment", "radiance": 1}], "shapes": [{"type": "mesh", "positions": ["#,
    );
    for j in 0..=n {
        for i in 0..=n {
            let sep = if i == 0 && j == 0 { "" } else { "," };
            let _ = write!(
                s,
                "{sep}[{:.5},{:.5},0]",
                i as f64 / n as f64,
                j as f64 / n as f64
            );
        }
    }
    s.push_str(r#"], "indices": ["#);
    let w = n + 1;
    for j in 0..n {
        for i in 0..n {
            let a = j * w + i;
            let sep = if i == 0 && j == 0 { "" } else { "," };
            let _ = write!(
                s,
                "{sep}[{},{},{}],[{},{},{}]",
                a,
                a + 1,
                a + w,
                a + 1,
                a + w + 1,
                a + w
            );
        }
    }
    s.push_str(r#"]}]}, "settings": {"spp": 1, "resolution": [16, 16]}}"#);
    s
}

/// (RssAnon, VmHWM) of a process, in bytes: the heap and stacks resident
/// now (the binary's own pages, which count in VmRSS as more code runs,
/// left out), and the peak of everything.
fn rss(pid: u32) -> (u64, u64) {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kb = |key: &str| {
        text.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
            * 1024
    };
    (kb("RssAnon:"), kb("VmHWM:"))
}

#[test]
fn a_big_inline_mesh_parses_compactly_and_gives_its_memory_back() {
    let dir = temp_dir("fault-mem");
    let mut cmd = radiant();
    cmd.args([
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--max-body-bytes",
        "33554432",
    ])
    .arg("--data-dir")
    .arg(&dir)
    .stderr(Stdio::null());
    let server = serve(cmd);
    let pid = server.child.0.id();
    let c = Client {
        addr: authority(&server.base),
    };
    // Warm up (thread pools, the bundled scenes), then the baseline.
    let (_, job) = c.post("/v1/jobs", &tiny_job());
    c.ended(job["id"].as_str().unwrap());
    let (base, _) = rss(pid);
    let n = 400; // 320 000 triangles, 160 801 vertices
    let body = grid_scene(n);
    let tris = 2 * n * n;
    let a = send(
        &c.addr,
        "POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json",
        body.as_bytes(),
    );
    assert_eq!(a.status, 201, "{}", String::from_utf8_lossy(&a.body));
    let v = c.ended(a.json()["id"].as_str().unwrap());
    assert_eq!(v["status"], "completed", "{v}");
    // What stays resident once the server is idle again.
    let mut after = u64::MAX;
    let mut peak = 0;
    for _ in 0..10 {
        std::thread::sleep(Duration::from_millis(200));
        let (now, p) = rss(pid);
        (after, peak) = (after.min(now), p);
    }
    let per_tri = (peak.saturating_sub(base)) as f64 / tris as f64;
    let kept = after.saturating_sub(base);
    println!(
        "inline mesh of {tris} triangles ({} bytes of JSON): anonymous RSS {} MB before, peak RSS {} MB ({per_tri:.0} bytes a triangle), anonymous RSS {} MB after",
        body.len(),
        base >> 20,
        peak >> 20,
        after >> 20
    );
    // The parse reads the text straight into arrays (a JSON value tree
    // would cost ~1 kB a triangle on its own); building the render scene
    // needs its share too.
    assert!(
        per_tri < 1000.0,
        "the peak grew by {per_tri:.0} bytes a triangle"
    );
    // After the job the memory goes back to the OS (glibc would keep it).
    assert!(
        kept < 64 << 20,
        "{} MB more resident after the job than before it",
        kept >> 20
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scenes_over_the_parse_budget_wait_their_turn_and_all_go_through() {
    let mut c = config("fault-parse-budget");
    c.concurrency = 0;
    // Each body below is bigger than the whole budget: each takes all of
    // it in turn (none can wait for more room than there is).
    c.limits.max_parse_bytes = 1024;
    let (state, router) = start(c).await;
    let mut scene = serde_json::from_str::<Value>(&grid_scene(12)).unwrap();
    scene["settings"] = json!({"spp": 1, "resolution": [4, 4]});
    assert!(scene.to_string().len() > 4096);
    let mut all = Vec::new();
    for _ in 0..8 {
        let (router, scene) = (router.clone(), scene.clone());
        all.push(tokio::spawn(
            async move { post_json(&router, &scene).await },
        ));
    }
    for h in all {
        let (s, v) = h.await.unwrap();
        assert_eq!(s, StatusCode::CREATED, "{v}");
    }
    state.shutdown().await;
}
