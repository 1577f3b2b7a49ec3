//! Speed against error over HTTP: a job's report and its plot, references
//! (bundled, uploaded, another job), and comparisons of strategies ×
//! samplers.

use crate::common::server::*;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::{json, Value};
use std::time::Duration;

async fn upload(router: &axum::Router, content_type: &str, bytes: Vec<u8>) -> (StatusCode, Value) {
    let req = Request::post("/v1/references")
        .header("content-type", content_type)
        .body(Body::from(bytes))
        .unwrap();
    let (s, _, b) = call(router, req).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

fn f(v: &Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("expected a number, got {v}"))
}

/// The Cornell box's bundled reference (Mitsuba's, 256², 7 bounces).
fn cbox_reference() -> radiant::render::Image {
    radiant::image::read_exr(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/references/cornell-box.exr"
    )))
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_with_a_bundled_reference_reports_its_true_error() {
    let (state, router) = start(config("report-bundled")).await;
    let spec = spec();
    let (s, job) = post_json(
        &router,
        &json!({
            "scene": "cornell-box",
            "settings": {"spp": 16, "max_depth": 7, "rr_depth": 4, "sampler": "independent"},
            "reference": {"bundled": "cornell-box"},
        }),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{job}");
    check_schema(&spec, "Job", &job);
    assert_eq!(job["reference"], json!({"bundled": "cornell-box"}));
    let id = job["id"].as_str().unwrap().to_string();
    // A queued job's report has no points yet but is well formed.
    let (s, early) = get_json(&router, &format!("/v1/jobs/{id}/report")).await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "JobReport", &early);

    let done = wait_job(&router, &id, status_is("completed")).await;
    assert_eq!(done["links"]["report"], format!("/v1/jobs/{id}/report"));
    let (s, report) = get_json(&router, &format!("/v1/jobs/{id}/report")).await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "JobReport", &report);
    assert_eq!(report["status"], "completed");
    assert_eq!(report["efficiency_basis"], "true_rel_mse");
    assert_eq!(report["strategy"], "mis");
    assert_eq!(report["sampler"], "independent");
    let points = report["points"].as_array().unwrap();
    assert!(points.len() >= 2, "{report}");
    let last = points.last().unwrap();
    assert_eq!(last["spp"], 16);
    for p in points {
        assert!(
            p["true_error"].is_object(),
            "every point has the true error: {p}"
        );
        assert!(f(&p["seconds"]) > 0.0);
        let eff = f(&p["efficiency"]);
        let expect = 1.0 / (f(&p["true_error"]["rel_mse"]) * f(&p["seconds"]));
        assert!((eff - expect).abs() <= 1e-9 * expect, "{p}");
    }
    // Points come in order, and the true error falls with spp.
    for w in points.windows(2) {
        assert!(f(&w[1]["seconds"]) > f(&w[0]["seconds"]));
        assert!(w[1]["spp"].as_u64() >= w[0]["spp"].as_u64());
    }
    let first = &points[0];
    assert!(
        first["spp"].as_u64().unwrap() <= 4,
        "the first point comes early: {first}"
    );
    assert!(
        f(&last["true_error"]["rmse"]) < f(&first["true_error"]["rmse"]),
        "{first} → {last}"
    );
    // The last point is the final image against the reference, exactly.
    let (s, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    assert_eq!(s, StatusCode::OK);
    let img = radiant::image::decode_exr(&exr).unwrap();
    let te = radiant::report::true_error(&img, &cbox_reference()).unwrap();
    let rmse = f(&last["true_error"]["rmse"]);
    assert!(
        (rmse - te.rmse).abs() <= 1e-9 * te.rmse,
        "{rmse} vs {}",
        te.rmse
    );
    assert!((f(&last["true_error"]["mae"]) - te.mae).abs() <= 1e-9 * te.mae);

    let (s, headers, svg) = call(
        &router,
        Request::get(format!("/v1/jobs/{id}/report.svg"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(headers["content-type"], "image/svg+xml");
    let svg = String::from_utf8(svg).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("RMSE"), "{svg}");
    assert!(svg.contains("<polyline"), "the series is drawn: {svg}");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploaded_references_and_their_errors() {
    let (state, router) = start(config("report-upload")).await;
    let spec = spec();
    let (s, list) = get_json(&router, "/v1/references").await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "ReferenceList", &list);
    assert_eq!(list["bundled"][0]["name"], "cornell-box");

    // Bad uploads.
    let (s, err) = upload(&router, "image/x-exr", b"not an exr".to_vec()).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{err}");
    assert_eq!(err["error"]["code"], "invalid_reference");
    check_schema(&spec, "Error", &err);
    let (s, err) = upload(&router, "image/png", b"\x89PNG".to_vec()).await;
    assert_eq!(s, StatusCode::UNSUPPORTED_MEDIA_TYPE, "{err}");

    // A flat grey 32² reference: the error of a 32² Cornell box against it
    // is whatever it is, but it must be the error against *that* image.
    let mut grey = radiant::render::Image::new(32, 32);
    for p in &mut grey.data {
        *p = [0.25, 0.25, 0.25];
    }
    let bytes = radiant::image::encode_exr(&grey).unwrap();
    let (s, up) = upload(&router, "image/x-exr", bytes.clone()).await;
    assert_eq!(s, StatusCode::CREATED, "{up}");
    check_schema(&spec, "UploadedReference", &up);
    assert_eq!(up["resolution"], json!([32, 32]));
    let uid = up["id"].as_str().unwrap().to_string();
    let (s, back) = get(&router, &format!("/v1/references/{uid}")).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(back, bytes);

    let mut job = tiny(4);
    job["reference"] = up["use_as"].clone();
    let (s, j) = post_json(&router, &job).await;
    assert_eq!(s, StatusCode::CREATED, "{j}");
    let id = j["id"].as_str().unwrap().to_string();
    wait_job(&router, &id, status_is("completed")).await;
    let (_, report) = get_json(&router, &format!("/v1/jobs/{id}/report")).await;
    let last = report["points"].as_array().unwrap().last().unwrap().clone();
    let (_, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    let te =
        radiant::report::true_error(&radiant::image::decode_exr(&exr).unwrap(), &grey).unwrap();
    assert!((f(&last["true_error"]["rmse"]) - te.rmse).abs() <= 1e-9 * te.rmse);

    // References that do not fit or do not exist: 422 at /reference.
    let cases = [
        (
            json!({"bundled": "cornell-box"}),
            "reference_mismatch",
            "/reference",
        ),
        (
            json!({"bundled": "nope"}),
            "unknown_reference",
            "/reference",
        ),
        (
            json!({"upload": "00000000-0000-4000-8000-000000000000"}),
            "unknown_reference",
            "/reference",
        ),
        (
            json!({"job": "00000000-0000-4000-8000-000000000000"}),
            "unknown_reference",
            "/reference",
        ),
        (
            json!({"job": "not-a-uuid"}),
            "invalid_request",
            "/reference",
        ),
        (json!({"file": "x.exr"}), "invalid_request", "/reference"),
    ];
    for (reference, code, path) in cases {
        let mut job = tiny(4);
        job["reference"] = reference.clone();
        let (s, err) = post_json(&router, &job).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{reference}: {err}");
        assert_eq!(err["error"]["code"], code, "{reference}: {err}");
        assert_eq!(err["error"]["path"], path, "{reference}: {err}");
        check_schema(&spec, "Error", &err);
    }
    let (s, err) = get_json(&router, "/v1/references/nope").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(err["error"]["code"], "reference_not_found");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_waits_for_its_reference_job_and_fails_if_that_is_canceled() {
    let mut c = config("report-depends");
    c.concurrency = 2;
    let (state, router) = start(c).await;
    let (_, a) = post_json(&router, &long()).await;
    let a_id = a["id"].as_str().unwrap().to_string();
    let mut b = tiny(4);
    b["reference"] = json!({"job": a_id});
    let (s, b) = post_json(&router, &b).await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    let b_id = b["id"].as_str().unwrap().to_string();
    wait_job(&router, &a_id, status_is("running")).await;
    // Two workers, but B waits for A.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, bv) = get_json(&router, &format!("/v1/jobs/{b_id}")).await;
    assert_eq!(bv["status"], "queued", "{bv}");
    let (s, _) = delete(&router, &format!("/v1/jobs/{a_id}")).await;
    assert_eq!(s, StatusCode::OK);
    let bv = wait_job(&router, &b_id, |v| v["status"] == "failed").await;
    assert_eq!(bv["error"]["code"], "reference_unavailable", "{bv}");
    assert!(
        bv["error"]["message"]
            .as_str()
            .unwrap()
            .contains("canceled"),
        "{bv}"
    );
    // A canceled job cannot be named as a reference any more.
    let mut c2 = tiny(4);
    c2["reference"] = json!({"job": a_id});
    let (s, err) = post_json(&router, &c2).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(err["error"]["code"], "reference_unavailable");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_comparison_renders_its_reference_first_and_ranks_by_efficiency() {
    let mut c = config("comparison");
    c.concurrency = 2;
    let (state, router) = start(c).await;
    let spec = spec();
    let (s, cmp) = post_json_to(
        &router,
        "/v1/comparisons",
        &json!({
            "scene": "small-light",
            "settings": {"spp": 16, "max_depth": 1, "resolution": [24, 24]},
            "strategies": ["cosine", "mis"],
            "samplers": ["independent", "sobol"],
            "reference_spp": 512,
        }),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{cmp}");
    check_schema(&spec, "Comparison", &cmp);
    assert_eq!(cmp["jobs"].as_array().unwrap().len(), 4);
    let id = cmp["id"].as_str().unwrap().to_string();
    let ref_job = cmp["reference_job"].as_str().unwrap().to_string();
    assert_eq!(cmp["reference"], json!({"job": ref_job}));

    let mut done = Value::Null;
    for _ in 0..3000 {
        let (s, v) = get_json(&router, &format!("/v1/comparisons/{id}")).await;
        assert_eq!(s, StatusCode::OK, "{v}");
        if v["status"] == "completed" {
            done = v;
            break;
        }
        assert!(v["status"] != "failed", "{v}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    check_schema(&spec, "Comparison", &done);
    let rows = done["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4, "{done}");
    assert_eq!(f(&rows[0]["relative"]), 1.0);
    for w in rows.windows(2) {
        assert!(f(&w[0]["efficiency"]) >= f(&w[1]["efficiency"]));
    }
    // On a small light, light sampling is orders of magnitude ahead.
    assert_eq!(rows[0]["strategy"], "mis", "{done}");
    assert_eq!(rows[1]["strategy"], "mis", "{done}");

    // The reference ran first: every member started after it finished.
    let (_, r) = get_json(&router, &format!("/v1/jobs/{ref_job}")).await;
    assert_eq!(r["settings"]["spp"], 512);
    assert_eq!(r["settings"]["strategy"], "mis");
    assert_eq!(r["settings"]["sampler"], "sobol");
    let ref_end = r["finished_at"].as_str().unwrap().to_string();
    for m in done["jobs"].as_array().unwrap() {
        let (_, j) = get_json(&router, &format!("/v1/jobs/{}", m["job"].as_str().unwrap())).await;
        assert!(j["started_at"].as_str().unwrap() >= ref_end.as_str(), "{j}");
        assert_eq!(j["settings"]["spp"], 16);
        assert_eq!(j["reference"], json!({"job": ref_job}));
    }
    let (s, svg) = get(&router, &format!("/v1/comparisons/{id}/report.svg")).await;
    assert_eq!(s, StatusCode::OK);
    let svg = String::from_utf8(svg).unwrap();
    assert!(svg.matches("<polyline").count() >= 4, "{svg}");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_comparisons_get_clear_errors() {
    let mut c = config("comparison-errors");
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let cases = [
        // The furnace has a point light: only light sampling reaches it.
        (
            json!({"scene": "furnace", "strategies": ["cosine", "uniform"]}),
            "invalid_request",
            "/strategies",
        ),
        (
            json!({"scene": "small-light", "settings": {"spp": null, "time_limit_s": 1},
                   "samplers": ["hammersley"]}),
            "invalid_request",
            "/samplers",
        ),
        (
            json!({"scene": "small-light", "reference_spp": 100000000}),
            "limit_exceeded",
            "/reference_spp",
        ),
        (
            json!({"scene": "small-light", "strategies": ["fastest"]}),
            "invalid_request",
            "/strategies/0",
        ),
        (
            json!({"scene": "furnace", "reference": {"bundled": "cornell-box"}}),
            "reference_mismatch",
            "/reference",
        ),
        (json!({"scene": "nope"}), "unknown_scene", "/scene"),
        (
            json!({"scene": "small-light", "settings": {"spp": 0}}),
            "invalid_settings",
            "/settings/spp",
        ),
    ];
    for (body, code, path) in cases {
        let (s, err) = post_json_to(&router, "/v1/comparisons", &body).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {err}");
        assert_eq!(err["error"]["code"], code, "{body}: {err}");
        assert_eq!(err["error"]["path"], path, "{body}: {err}");
    }
    // Time-only budgets leave out the samplers that need their count in
    // advance (stratified, Hammersley), and say so.
    let (s, cmp) = post_json_to(
        &router,
        "/v1/comparisons",
        &json!({"scene": "small-light", "settings": {"spp": null, "time_limit_s": 1},
                "strategies": ["mis"]}),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{cmp}");
    let samplers: Vec<&str> = cmp["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["sampler"].as_str().unwrap())
        .collect();
    assert_eq!(samplers, ["independent", "halton", "sobol"], "{cmp}");
    let skipped = cmp["skipped"].to_string();
    assert!(
        skipped.contains("stratified") && skipped.contains("hammersley"),
        "{cmp}"
    );
    let (s, err) = get_json(&router, "/v1/comparisons/nope").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(err["error"]["code"], "comparison_not_found");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_store_from_before_references_is_upgraded() {
    use sqlx::sqlite::SqliteConnectOptions;
    let dir = temp_dir("report-upgrade");
    {
        let pool = sqlx::SqlitePool::connect_with(
            SqliteConnectOptions::new()
                .filename(dir.join("radiant.db"))
                .create_if_missing(true),
        )
        .await
        .unwrap();
        // The job table as the first release made it.
        sqlx::raw_sql(
            "CREATE TABLE jobs (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE, \
             status TEXT NOT NULL, priority INTEGER NOT NULL DEFAULT 0, scene TEXT NOT NULL, \
             scene_name TEXT, settings TEXT NOT NULL, width INTEGER NOT NULL, height INTEGER NOT NULL, \
             created_at INTEGER NOT NULL, started_at INTEGER, finished_at INTEGER, progress TEXT, \
             error_estimate TEXT, warnings TEXT NOT NULL DEFAULT '[]', error TEXT, \
             frames INTEGER NOT NULL DEFAULT 0, attempts INTEGER NOT NULL DEFAULT 0, \
             has_image INTEGER NOT NULL DEFAULT 0)",
        )
        .execute(&pool)
        .await
        .unwrap();
        pool.close().await;
    }
    let mut c = config("unused");
    c.data_dir = dir;
    let (state, router) = start(c).await;
    let (s, j) = post_json(&router, &tiny(2)).await;
    assert_eq!(s, StatusCode::CREATED, "{j}");
    let id = j["id"].as_str().unwrap().to_string();
    let done = wait_job(&router, &id, status_is("completed")).await;
    assert_eq!(done["reference"], Value::Null);
    state.shutdown().await;
}
