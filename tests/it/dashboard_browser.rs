//! The dashboard in a real headless browser (Debian's chromium, driven by
//! chromedriver over the W3C WebDriver protocol), against the real
//! `radiant serve` binary with tokens on and one CORS origin allowed:
//!
//! - the dashboard asks for the token, refuses a wrong one, then loads;
//! - a job submitted from its form shows a progress bar that advances;
//! - the `<img>` of the job's multipart stream shows a lit picture whose
//!   pixels change over time (read back through a canvas);
//! - cancel works from the table;
//! - a job to a target error from the form reaches the server with it, and
//!   its view shows the error → the target, met at the end;
//! - from a page on another origin, fetch (with a preflight) and
//!   EventSource reach the API when that origin is allowed, and are blocked
//!   by the browser when it is not.
//!
//! It is ignored by default, so a plain `cargo test` lists it as ignored
//! rather than passing it unseen; `cargo test -- --include-ignored` runs it
//! (as `.ci/run` does after installing chromium), and then a missing
//! chromium or chromedriver fails it by name. With RADIANT_DASHBOARD_SCREENSHOT=FILE it also renders the Cornell
//! box and saves a screenshot of the dashboard there (docs/dashboard.png).
//!
//! The WebDriver client is the few JSON commands below over reqwest (already
//! a dev-dependency), rather than a WebDriver crate and its TLS stack.

use crate::common::process::{radiant, serve, Reap};
use base64::Engine;
use serde_json::{json, Value};
use std::net::{SocketAddr, TcpListener};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TOKEN: &str = "browser-test-token-0123456789";

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn find(cands: &[&str]) -> Option<PathBuf> {
    for c in cands {
        let p = PathBuf::from(c);
        if p.is_file() {
            return Some(p);
        }
        if let Ok(path) = std::env::var("PATH") {
            for dir in std::env::split_paths(&path) {
                let q = dir.join(c);
                if q.is_file() {
                    return Some(q);
                }
            }
        }
    }
    None
}

struct Session {
    http: reqwest::Client,
    base: String,
}

impl Session {
    async fn cmd(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}{path}", self.base);
        let mut r = self.http.request(method.clone(), &url);
        if let Some(b) = body {
            r = r.json(&b);
        }
        let resp = r
            .send()
            .await
            .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        let status = resp.status();
        let v: Value = resp.json().await.unwrap_or(Value::Null);
        assert!(
            status.is_success(),
            "WebDriver {method} {path}: {status} {v}"
        );
        v["value"].clone()
    }

    async fn goto(&self, url: &str) {
        self.cmd(reqwest::Method::POST, "/url", Some(json!({ "url": url })))
            .await;
    }

    /// Runs `body` (a function body; `arguments` holds `args`).
    async fn js(&self, body: &str, args: Value) -> Value {
        self.cmd(
            reqwest::Method::POST,
            "/execute/sync",
            Some(json!({"script": body, "args": args})),
        )
        .await
    }

    /// Runs `body`, an async function body; its return value comes back.
    async fn js_async(&self, body: &str, args: Value) -> Value {
        let script = format!(
            "const done = arguments[arguments.length - 1];\
             (async (...arguments) => {{ {body} }})(...Array.prototype.slice.call(arguments, 0, -1))\
             .then(done, (e) => done({{thrown: String(e)}}));"
        );
        self.cmd(
            reqwest::Method::POST,
            "/execute/async",
            Some(json!({"script": script, "args": args})),
        )
        .await
    }

    async fn element(&self, css: &str) -> String {
        let v = self
            .cmd(
                reqwest::Method::POST,
                "/element",
                Some(json!({"using": "css selector", "value": css})),
            )
            .await;
        v.as_object()
            .and_then(|o| o.values().next())
            .and_then(|v| v.as_str())
            .unwrap_or_else(|| panic!("no element {css}: {v}"))
            .to_string()
    }

    async fn click(&self, css: &str) {
        let e = self.element(css).await;
        self.cmd(
            reqwest::Method::POST,
            &format!("/element/{e}/click"),
            Some(json!({})),
        )
        .await;
    }

    async fn type_into(&self, css: &str, text: &str) {
        let e = self.element(css).await;
        self.cmd(
            reqwest::Method::POST,
            &format!("/element/{e}/clear"),
            Some(json!({})),
        )
        .await;
        self.cmd(
            reqwest::Method::POST,
            &format!("/element/{e}/value"),
            Some(json!({ "text": text })),
        )
        .await;
    }

    async fn screenshot(&self) -> Vec<u8> {
        let v = self.cmd(reqwest::Method::GET, "/screenshot", None).await;
        base64::engine::general_purpose::STANDARD
            .decode(v.as_str().unwrap())
            .unwrap()
    }

    /// Polls a JS expression until it is truthy; returns its value.
    async fn wait_for(&self, expr: &str, args: Value, secs: u64, what: &str) -> Value {
        let end = Instant::now() + Duration::from_secs(secs);
        loop {
            let v = self.js(&format!("return ({expr});"), args.clone()).await;
            let truthy = match &v {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64() != Some(0.0),
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if truthy {
                return v;
            }
            if Instant::now() > end {
                let text = self
                    .js(
                        "return document.body ? document.body.innerText : ''",
                        json!([]),
                    )
                    .await;
                panic!("timed out after {secs} s waiting for {what} ({expr}); page text:\n{text}");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

/// A tiny page server on another port: another origin.
async fn other_origin() -> (SocketAddr, tokio::task::JoinHandle<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = axum::Router::new().route(
        "/",
        axum::routing::get(|| async {
            axum::response::Html(
                "<!doctype html><title>another origin</title><p>a page elsewhere</p>",
            )
        }),
    );
    let h = tokio::spawn(async move {
        let _ = axum::serve(listener, app).await;
    });
    (addr, h)
}

/// The picture in `#live`, read through a canvas: size, mean and a hash.
const READ_PIXELS: &str = r#"
const img = document.getElementById('live');
if (!img.naturalWidth) return null;
const c = document.createElement('canvas');
c.width = img.naturalWidth; c.height = img.naturalHeight;
const g = c.getContext('2d');
g.drawImage(img, 0, 0);
const d = g.getImageData(0, 0, c.width, c.height).data;
let sum = 0, hash = 2166136261;
for (let i = 0; i < d.length; i++) { sum += d[i]; hash = Math.imul(hash ^ d[i], 16777619) >>> 0; }
return {w: c.width, h: c.height, mean: sum / d.length, hash};
"#;

/// From the current page: fetch with a bearer token (a preflight), POST a
/// share, and an EventSource on `events`.
const CROSS_ORIGIN: &str = r#"
const [api, token, events] = arguments;
const out = {};
try {
  const r = await fetch(api + '/v1/jobs', {headers: {Authorization: 'Bearer ' + token}});
  out.list = r.status;
  out.total = (await r.json()).total;
} catch (e) { out.list = 'blocked'; }
try {
  const r = await fetch(api + '/v1/events/share', {method: 'POST',
    headers: {Authorization: 'Bearer ' + token, 'Content-Type': 'application/json'},
    body: JSON.stringify({ttl_s: 60})});
  out.share = r.status;
} catch (e) { out.share = 'blocked'; }
try {
  const r = await fetch(api + '/v1/jobs');
  out.unauthorized = r.status;
  out.challenge = r.headers.get('WWW-Authenticate');
} catch (e) { out.unauthorized = 'blocked'; }
out.sse = await new Promise((resolve) => {
  const es = new EventSource(api + events);
  const t = setTimeout(() => { es.close(); resolve('timeout'); }, 15000);
  es.addEventListener('snapshot', (m) => {
    clearTimeout(t); es.close(); resolve('snapshot of ' + JSON.parse(m.data).jobs.length);
  });
  es.onerror = () => { clearTimeout(t); es.close(); resolve('error'); };
});
return out;
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs Debian's chromium and chromium-driver: cargo test -- --include-ignored (.ci/run installs them)"]
async fn the_dashboard_in_a_real_browser() {
    let chromium = find(&["chromium", "chromium-browser", "google-chrome"]);
    let driver = find(&["chromedriver"]);
    let missing: Vec<&str> = [
        ("chromium", chromium.is_none()),
        ("chromedriver", driver.is_none()),
    ]
    .into_iter()
    .filter_map(|(name, gone)| gone.then_some(name))
    .collect();
    let (Some(chromium), Some(driver)) = (chromium, driver) else {
        panic!(
            "the browser test needs {} on PATH: apt-get install -y chromium chromium-driver",
            missing.join(" and ")
        );
    };
    let tmp = std::env::temp_dir().join(format!("radiant-browser-{}", uuid::Uuid::new_v4()));
    std::fs::create_dir_all(&tmp).unwrap();

    // Two other origins: one allowed, one not.
    let (allowed, _a) = other_origin().await;
    let (denied, _d) = other_origin().await;
    let allowed_origin = format!("http://{allowed}");

    // The real server binary, tokens on (loopback would leave them off).
    let mut cmd = radiant();
    cmd.args(["serve", "--addr", "127.0.0.1:0", "--auth", "on"])
        .arg("--data-dir")
        .arg(tmp.join("data"))
        .args([
            "--frame-interval-ms",
            "150",
            "--cors-origin",
            &allowed_origin,
        ])
        .env("RADIANT_TOKEN", TOKEN)
        .stderr(Stdio::inherit());
    let server = serve(cmd);
    let api = server.base.clone();

    // chromedriver and a session.
    let port = free_port();
    let _driver = Reap(
        Command::new(&driver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts"),
    );
    let http = reqwest::Client::new();
    let wd = format!("http://127.0.0.1:{port}");
    let t0 = Instant::now();
    while http.get(format!("{wd}/status")).send().await.is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "chromedriver never answered"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let profile = tmp.join("profile");
    let caps = json!({"capabilities": {"alwaysMatch": {
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": chromium,
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                     "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync",
                     "--window-size=1280,1000", "--hide-scrollbars",
                     format!("--user-data-dir={}", profile.display())]
        }
    }}});
    let resp: Value = http
        .post(format!("{wd}/session"))
        .json(&caps)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let sid = resp["value"]["sessionId"]
        .as_str()
        .unwrap_or_else(|| panic!("no session: {resp}"))
        .to_string();
    let s = Session {
        http: http.clone(),
        base: format!("{wd}/session/{sid}"),
    };
    s.cmd(
        reqwest::Method::POST,
        "/timeouts",
        Some(json!({"script": 30000, "pageLoad": 30000})),
    )
    .await;

    // The dashboard asks for the token; a wrong one is refused.
    s.goto(&format!("{api}/")).await;
    s.wait_for(
        "!document.getElementById('login').hidden",
        json!([]),
        20,
        "the token prompt",
    )
    .await;
    s.type_into("#token", "not-the-right-token-at-all").await;
    s.click("#login-form button").await;
    let msg = s
        .wait_for(
            "!document.getElementById('login-error').hidden && document.getElementById('login-error').textContent",
            json!([]),
            20,
            "the refusal",
        )
        .await;
    assert!(msg.as_str().unwrap().contains("refused"), "{msg}");
    s.type_into("#token", TOKEN).await;
    s.click("#login-form button").await;
    s.wait_for(
        "!document.getElementById('main').hidden && [...document.querySelectorAll('#scene option')].some(o => o.value === 'cornell-box')",
        json!([]),
        20,
        "the dashboard with the bundled scenes",
    )
    .await;
    let stored = s
        .js("return sessionStorage.getItem('radiant.token')", json!([]))
        .await;
    assert_eq!(stored, TOKEN, "the token is kept in sessionStorage");
    s.wait_for(
        "document.getElementById('conn').dataset.state === 'live'",
        json!([]),
        20,
        "the live stream",
    )
    .await;

    // Submit a long Cornell box render from the form.
    s.js(
        "document.getElementById('scene').value = 'cornell-box'",
        json!([]),
    )
    .await;
    s.type_into("#spp", "60000").await;
    s.type_into("#size", "96").await;
    s.click("#submit").await;
    let id = s
        .wait_for(
            "(document.querySelector('#jobs tr.job[data-status=\"running\"]') || {}).dataset?.id",
            json!([]),
            30,
            "a running job in the table",
        )
        .await;
    let id = id.as_str().unwrap().to_string();
    let bar = format!("#jobs tr[data-id=\"{id}\"] .bar");
    const FRACTION: &str = "return Number(document.querySelector(arguments[0]).dataset.fraction)";
    let f1 = s.js(FRACTION, json!([bar])).await.as_f64().unwrap();
    let t0 = Instant::now();
    let mut f2 = f1;
    // Polled, not timed: a loaded machine renders slower, not wrongly.
    while f2 <= f1 {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the progress bar never advanced from {f1}"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
        f2 = s.js(FRACTION, json!([bar])).await.as_f64().unwrap();
    }
    eprintln!(
        "progress bar: {f1:.4} then {f2:.4} {:.1} s later",
        t0.elapsed().as_secs_f64()
    );
    let width = s
        .js(
            "return document.querySelector(arguments[0] + ' .fill').style.width",
            json!([bar]),
        )
        .await;
    assert!(width.as_str().unwrap().ends_with('%'), "{width}");

    // The live view: the submitted job is selected and its frames stream in.
    let src = s
        .js("return document.getElementById('live').src", json!([]))
        .await;
    let src = src.as_str().unwrap();
    assert!(
        src.contains(&format!("/v1/jobs/{id}/frames?token=v1.{id}.read.")),
        "{src}"
    );
    let first = s
        .wait_for(
            &format!("(() => {{ {READ_PIXELS} }})()"),
            json!([]),
            30,
            "a frame in the <img>",
        )
        .await;
    assert_eq!(first["w"], 96, "{first}");
    assert!(
        first["mean"].as_f64().unwrap() > 10.0,
        "the Cornell box is lit: {first}"
    );
    let mut later = first.clone();
    let t0 = Instant::now();
    while later["hash"] == first["hash"] {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the picture never changed"
        );
        tokio::time::sleep(Duration::from_millis(500)).await;
        later = s.js(READ_PIXELS, json!([])).await;
    }
    assert_eq!(later["w"], 96);
    eprintln!("<img> pixels: {first} then {later}");
    let spp_text = s
        .js(
            "return document.getElementById('v-spp').textContent",
            json!([]),
        )
        .await;
    assert!(
        spp_text.as_str().unwrap().ends_with("/ 60000"),
        "{spp_text}"
    );
    // The convergence plot: shown, or (a 404 while there is none) a note.
    s.wait_for(
        "!document.getElementById('report').hidden || !document.getElementById('report-none').hidden",
        json!([]),
        10,
        "the report or its absence",
    )
    .await;
    let plot = s
        .js("const r = document.getElementById('report'); return r.hidden ? 'none' : r.naturalWidth + 'px wide'", json!([]))
        .await;
    eprintln!("convergence plot: {plot}");

    // From other origins: allowed one works, the other is blocked.
    let events_url: Value = http
        .post(format!("{api}/v1/events/share"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let events_url = events_url["url"].as_str().unwrap().to_string();
    s.goto(&format!("{allowed_origin}/")).await;
    let ok = s
        .js_async(CROSS_ORIGIN, json!([api, TOKEN, events_url]))
        .await;
    assert_eq!(ok["list"], 200, "allowed origin: {ok}");
    assert_eq!(ok["share"], 200, "allowed origin, preflighted POST: {ok}");
    assert_eq!(ok["unauthorized"], 401, "the 401 is readable: {ok}");
    assert!(
        ok["challenge"].as_str().unwrap_or("").starts_with("Bearer"),
        "{ok}"
    );
    assert_eq!(
        ok["sse"], "snapshot of 1",
        "allowed origin, EventSource: {ok}"
    );
    eprintln!("from the allowed origin: {ok}");
    s.goto(&format!("http://{denied}/")).await;
    let no = s
        .js_async(CROSS_ORIGIN, json!([api, TOKEN, events_url]))
        .await;
    assert_eq!(no["list"], "blocked", "other origin: {no}");
    assert_eq!(no["share"], "blocked", "{no}");
    assert_eq!(no["unauthorized"], "blocked", "{no}");
    assert_eq!(no["sse"], "error", "{no}");
    eprintln!("from another origin: {no}");

    // Back on the dashboard (the token is still in this tab's session):
    // cancel the job from the table.
    s.goto(&format!("{api}/")).await;
    s.wait_for(
        "document.querySelector(arguments[0])",
        json!([format!("#jobs tr[data-id=\"{id}\"] .cancel")]),
        20,
        "the job's row",
    )
    .await;
    s.click(&format!("#jobs tr[data-id=\"{id}\"] .cancel"))
        .await;
    s.wait_for(
        "document.querySelector(arguments[0]).dataset.status === 'canceled'",
        json!([format!("#jobs tr[data-id=\"{id}\"]")]),
        20,
        "the job canceled",
    )
    .await;

    // A job to a target error from the form: the server gets the target,
    // and the job's view shows the error → the target, met at the end.
    s.type_into("#spp", "4096").await;
    s.type_into("#size", "32").await;
    s.type_into("#target-error", "0.05").await;
    // With the direct control variate, chosen from its menu.
    s.click("#control-variate option:nth-child(2)").await;
    s.click("#submit").await;
    let tid = s
        .wait_for(
            "(() => { const r = document.querySelector('#jobs tr.job'); return r && r.dataset.id !== arguments[0] && r.dataset.id; })()",
            json!([id]),
            30,
            "the target-error job in the table",
        )
        .await;
    let tid = tid.as_str().unwrap().to_string();
    let job: Value = http
        .get(format!("{api}/v1/jobs/{tid}"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(job["settings"]["target_error"], 0.05, "{job}");
    assert_eq!(job["settings"]["control_variate"], "direct", "{job}");
    let shown = s
        .wait_for(
            "(() => { const t = document.getElementById('v-target').textContent; return t.endsWith('(met)') && t; })()",
            json!([]),
            60,
            "error → target, met",
        )
        .await;
    let shown = shown.as_str().unwrap();
    assert!(shown.contains(" → 5.00%"), "{shown}");
    let settings = s
        .js(
            "return document.getElementById('v-settings').textContent;",
            json!([]),
        )
        .await;
    assert!(
        settings
            .as_str()
            .unwrap()
            .contains("direct control variate"),
        "{settings}"
    );
    eprintln!("error → target: {shown}");

    if let Some(path) = std::env::var_os("RADIANT_DASHBOARD_SCREENSHOT") {
        screenshot(&s, &http, &api, PathBuf::from(path)).await;
    }

    let _ = http.delete(&s.base).send().await;
    let _ = std::fs::remove_dir_all(&tmp);
}

/// A finished Cornell box selected, a second job running: the README's
/// picture of the dashboard.
async fn screenshot(s: &Session, http: &reqwest::Client, api: &str, path: PathBuf) {
    let post = |body: Value| {
        let http = http.clone();
        let api = api.to_string();
        async move {
            let v: Value = http
                .post(format!("{api}/v1/jobs"))
                .bearer_auth(TOKEN)
                .json(&body)
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            v["id"].as_str().unwrap().to_string()
        }
    };
    let cbox =
        post(json!({"scene": "cornell-box", "settings": {"spp": 384, "resolution": [256, 256]}}))
            .await;
    s.wait_for(
        "(document.querySelector(arguments[0]) || {}).dataset?.status === 'completed'",
        json!([format!("#jobs tr[data-id=\"{cbox}\"]")]),
        600,
        "the Cornell box rendered",
    )
    .await;
    post(json!({"scene": "spheres", "settings": {"spp": 4096, "resolution": [128, 128], "strategy": "light", "sampler": "halton"}})).await;
    s.click(&format!("#jobs tr[data-id=\"{cbox}\"]")).await;
    s.wait_for(
        "document.getElementById('live').naturalWidth === 256",
        json!([]),
        30,
        "the final image shown",
    )
    .await;
    s.wait_for(
        "[...document.querySelectorAll('#jobs tr.job[data-status=\"running\"] .bar')].some(b => Number(b.dataset.fraction) > 0.2)",
        json!([]),
        300,
        "the second job under way",
    )
    .await;
    let png = s.screenshot().await;
    std::fs::write(&path, png).unwrap();
    eprintln!("dashboard screenshot written to {}", path.display());
}
