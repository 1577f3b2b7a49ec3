//! Helpers of the server tests: a server in-process with its router, JSON
//! requests through it, and the spec's schemas.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use axum::Router;
use radiant::server::{self, AppState, Config};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::Duration;
use tower::ServiceExt;

pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("radiant-{tag}-{}", uuid::Uuid::new_v4()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn config(tag: &str) -> Config {
    let mut c = Config::new(temp_dir(tag));
    c.frame_interval = Duration::from_millis(20);
    c
}

pub async fn start(config: Config) -> (AppState, Router) {
    let state = server::start(config).await.expect("server starts");
    let router = server::app(state.clone());
    (state, router)
}

/// A tiny Cornell box job.
pub fn tiny(spp: u32) -> Value {
    json!({"scene": "cornell-box", "settings": {"spp": spp, "resolution": [32, 32]}})
}

/// A job that runs until canceled (or about a minute).
pub fn long() -> Value {
    json!({"scene": "cornell-box", "settings": {"spp": 60000, "resolution": [32, 32]}})
}

pub async fn call(
    router: &Router,
    req: Request<Body>,
) -> (StatusCode, axum::http::HeaderMap, Vec<u8>) {
    let resp = router.clone().oneshot(req).await.unwrap();
    let status = resp.status();
    let headers = resp.headers().clone();
    let body = axum::body::to_bytes(resp.into_body(), usize::MAX)
        .await
        .unwrap()
        .to_vec();
    (status, headers, body)
}

pub async fn get(router: &Router, uri: &str) -> (StatusCode, Vec<u8>) {
    let (s, _, b) = call(router, Request::get(uri).body(Body::empty()).unwrap()).await;
    (s, b)
}

pub async fn get_json(router: &Router, uri: &str) -> (StatusCode, Value) {
    let (s, b) = get(router, uri).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

/// Submits a job.
pub async fn post_json(router: &Router, body: &Value) -> (StatusCode, Value) {
    post_json_to(router, "/v1/jobs", body).await
}

/// POSTs JSON to `uri`.
pub async fn post_json_to(router: &Router, uri: &str, body: &Value) -> (StatusCode, Value) {
    let req = Request::post(uri)
        .header("content-type", "application/json")
        .body(Body::from(body.to_string()))
        .unwrap();
    let (s, _, b) = call(router, req).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

pub async fn delete(router: &Router, uri: &str) -> (StatusCode, Value) {
    let (s, _, b) = call(router, Request::delete(uri).body(Body::empty()).unwrap()).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

/// Polls a job until `pred` holds (panics after a minute: a hang guard,
/// not a timing assertion).
pub async fn wait_job(router: &Router, id: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let mut last = Value::Null;
    for _ in 0..3000 {
        let (s, v) = get_json(router, &format!("/v1/jobs/{id}")).await;
        assert_eq!(s, StatusCode::OK, "{v}");
        if pred(&v) {
            return v;
        }
        last = v;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("job {id} never reached the expected state; it is {last}");
}

pub fn status_is(s: &'static str) -> impl Fn(&Value) -> bool {
    move |v| v["status"] == s
}

pub const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";
pub const EXR_MAGIC: &[u8] = &[0x76, 0x2f, 0x31, 0x01];

/// The spec as JSON.
pub fn spec() -> Value {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap();
    serde_yaml::from_str(&text).unwrap()
}

/// Checks `instance` against `#/components/schemas/{name}` of the spec.
pub fn check_schema(spec: &Value, name: &str, instance: &Value) {
    let mut schema = spec.clone();
    schema["$ref"] = json!(format!("#/components/schemas/{name}"));
    let validator = jsonschema::draft202012::new(&schema).expect("the spec's schemas compile");
    let errors: Vec<String> = validator
        .iter_errors(instance)
        .map(|e| format!("{} at {}", e, e.instance_path))
        .collect();
    assert!(
        errors.is_empty(),
        "{name} does not match the spec: {errors:?}\n{instance}"
    );
}

/// A fresh, empty PostgreSQL database for one test, on the server given by
/// `RADIANT_TEST_DATABASE_URL` (`.ci/run` starts a throwaway one): its URL
/// and a pool on it. The farm's tests are `#[ignore]`d without one, and
/// run by `cargo test -- --include-ignored`, where a missing URL fails them
/// instead of passing them silently.
pub async fn fresh_database(tag: &str) -> (String, sqlx::PgPool) {
    let base = std::env::var("RADIANT_TEST_DATABASE_URL").expect(
        "RADIANT_TEST_DATABASE_URL is not set: the farm's tests need a PostgreSQL (.ci/postgres starts one)",
    );
    let admin = sqlx::PgPool::connect(&base)
        .await
        .expect("connect to RADIANT_TEST_DATABASE_URL");
    let name = format!("radiant_{tag}_{}", uuid::Uuid::new_v4().simple());
    sqlx::query(&format!("CREATE DATABASE {name}"))
        .execute(&admin)
        .await
        .unwrap();
    admin.close().await;
    // postgres://user@host:port/db?query -> .../name?query
    let (head, query) = base
        .split_once('?')
        .map_or((base.as_str(), ""), |(h, q)| (h, q));
    let cut = head
        .rfind('/')
        .filter(|i| *i > "postgres://".len())
        .unwrap_or(head.len());
    let mut url = format!("{}/{name}", &head[..cut]);
    if !query.is_empty() {
        url = format!("{url}?{query}");
    }
    let pool = sqlx::PgPool::connect(&url).await.unwrap();
    (url, pool)
}
