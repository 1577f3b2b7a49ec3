//! The API through the router (tower::ServiceExt::oneshot, no socket).

use crate::common::server::*;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::{json, Value};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn whole_lifecycle_of_a_job() {
    let (state, router) = start(config("lifecycle")).await;
    let spec = spec();
    let (s, _, body) = call(
        &router,
        Request::post("/v1/jobs")
            .header("content-type", "application/json")
            .body(Body::from(tiny(8).to_string()))
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED);
    let job: Value = serde_json::from_slice(&body).unwrap();
    check_schema(&spec, "Job", &job);
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(job["scene"], "cornell-box");
    assert_eq!(job["resolution"], json!([32, 32]));
    assert_eq!(job["progress"]["spp_target"], 8);

    let done = wait_job(&router, &id, status_is("completed")).await;
    check_schema(&spec, "Job", &done);
    assert_eq!(done["progress"]["spp"], 8);
    assert_eq!(done["progress"]["fraction"], 1.0);
    assert!(done["error_estimate"]["rmse"].as_f64().unwrap() > 0.0);
    assert!(done["has_image"].as_bool().unwrap());
    assert!(done["frames"].as_u64().unwrap() >= 1);
    assert_eq!(done["attempts"], 1);
    assert!(done["finished_at"].is_string());

    let (s, png) = get(&router, &format!("/v1/jobs/{id}/image.png")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(png.starts_with(PNG_MAGIC));
    let (s, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(exr.starts_with(EXR_MAGIC));
    let img = radiant::image::decode_exr(&exr).unwrap();
    assert_eq!((img.width, img.height), (32, 32));
    assert!(
        img.data.iter().any(|p| p[0] > 0.0),
        "the Cornell box is lit"
    );

    let (s, list) = get_json(&router, "/v1/jobs?status=completed").await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "JobList", &list);
    assert_eq!(list["total"], 1);
    assert_eq!(list["jobs"][0]["id"], id.as_str());
    let (_, list) = get_json(&router, "/v1/jobs?status=queued").await;
    assert_eq!(list["total"], 0);

    // A finished job's event stream is its final status; its frame stream
    // the final image.
    let (s, events) = get(&router, &format!("/v1/jobs/{id}/events")).await;
    assert_eq!(s, StatusCode::OK);
    let text = String::from_utf8(events).unwrap();
    assert!(text.starts_with("event: status\n"), "{text}");
    assert!(text.contains("\"completed\""));
    let (s, frames) = get(&router, &format!("/v1/jobs/{id}/frames")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(frames.windows(png.len()).any(|w| w == png.as_slice()));

    let (_, m) = get(&router, "/metrics").await;
    let m = String::from_utf8(m).unwrap();
    assert!(m.contains("radiant_jobs{state=\"completed\"} 1"), "{m}");
    assert!(m.contains("radiant_queue_length 0"));
    assert!(m.contains("radiant_samples_total 8192"), "{m}");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_while_running_keeps_the_last_frame() {
    let (state, router) = start(config("cancel-running")).await;
    let (s, job) = post_json(&router, &long()).await;
    assert_eq!(s, StatusCode::CREATED);
    let id = job["id"].as_str().unwrap().to_string();
    let running = wait_job(&router, &id, |v| {
        v["status"] == "running" && v["has_image"] == true
    })
    .await;
    assert!(running["progress"]["eta_s"].as_f64().unwrap() > 0.0);
    let (s, live_png) = get(&router, &format!("/v1/jobs/{id}/image.png")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(live_png.starts_with(PNG_MAGIC));

    let (s, canceled) = delete(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(s, StatusCode::OK, "{canceled}");
    assert_eq!(canceled["status"], "canceled");
    check_schema(&spec(), "Job", &canceled);
    let spp = canceled["progress"]["spp"].as_u64().unwrap();
    assert!(spp > 0 && spp < 60000, "{spp}");
    let (s, png) = get(&router, &format!("/v1/jobs/{id}/image.png")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(png.starts_with(PNG_MAGIC));
    let (s, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(exr.starts_with(EXR_MAGIC));
    // Canceling again is a no-op.
    let (s, again) = delete(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(again["status"], "canceled");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queue_cancel_and_limits_without_workers() {
    let mut c = config("queue");
    c.concurrency = 0; // nothing runs: the queue only fills
    c.limits.max_queue = 2;
    let (state, router) = start(c).await;
    let (s, a) = post_json(&router, &tiny(4)).await;
    assert_eq!(s, StatusCode::CREATED);
    let (s, _) = post_json(&router, &tiny(4)).await;
    assert_eq!(s, StatusCode::CREATED);
    let (s, _, body) = call(
        &router,
        Request::post("/v1/jobs")
            .header("content-type", "application/json")
            .body(Body::from(tiny(4).to_string()))
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::TOO_MANY_REQUESTS);
    let err: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(err["error"]["code"], "queue_full");
    check_schema(&spec(), "Error", &err);

    let id = a["id"].as_str().unwrap();
    let (s, err) = get_json(&router, &format!("/v1/jobs/{id}/image.png")).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(err["error"]["code"], "no_image");
    let (s, v) = delete(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["status"], "canceled");
    assert!(v["finished_at"].is_string());
    let (_, list) = get_json(&router, "/v1/jobs?status=queued").await;
    assert_eq!(list["total"], 1);
    // One place is free again.
    let (s, _) = post_json(&router, &tiny(4)).await;
    assert_eq!(s, StatusCode::CREATED);

    // Paging.
    let (_, page) = get_json(&router, "/v1/jobs?limit=2").await;
    assert_eq!(page["jobs"].as_array().unwrap().len(), 2);
    assert_eq!(page["total"], 3);
    assert_eq!(page["next_offset"], 2);
    let (_, page2) = get_json(&router, "/v1/jobs?limit=2&offset=2").await;
    assert_eq!(page2["jobs"].as_array().unwrap().len(), 1);
    assert_eq!(page2["next_offset"], Value::Null);
    assert_eq!(page2["jobs"][0]["id"], id, "newest first");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_submissions_all_run() {
    let mut c = config("concurrent");
    c.concurrency = 2;
    let (state, router) = start(c).await;
    let posts = (0..16).map(|i| {
        let router = router.clone();
        async move {
            let body = json!({"scene": "cornell-box", "settings": {"spp": 2, "seed": i, "resolution": [16, 16]}});
            post_json(&router, &body).await
        }
    });
    let results = futures::future::join_all(posts).await;
    let mut ids = std::collections::HashSet::new();
    for (s, v) in &results {
        assert_eq!(*s, StatusCode::CREATED, "{v}");
        ids.insert(v["id"].as_str().unwrap().to_string());
    }
    assert_eq!(ids.len(), 16, "every job has its own id");
    for id in &ids {
        let v = wait_job(&router, id, |v| v["status"] == "completed").await;
        assert_eq!(v["attempts"], 1, "no job was claimed twice");
    }
    let (_, list) = get_json(&router, "/v1/jobs?status=completed&limit=100").await;
    assert_eq!(list["total"], 16);
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn higher_priority_runs_first() {
    let (state, router) = start(config("priority")).await;
    let (_, blocker) = post_json(&router, &long()).await;
    let blocker = blocker["id"].as_str().unwrap().to_string();
    wait_job(&router, &blocker, status_is("running")).await;
    let mut low = tiny(2);
    low["priority"] = json!(-5);
    let mut high = tiny(2);
    high["priority"] = json!(7);
    let (_, low) = post_json(&router, &low).await;
    let (_, high) = post_json(&router, &high).await;
    assert_eq!(high["priority"], 7);
    delete(&router, &format!("/v1/jobs/{blocker}")).await;
    let low = wait_job(&router, low["id"].as_str().unwrap(), status_is("completed")).await;
    let high = wait_job(
        &router,
        high["id"].as_str().unwrap(),
        status_is("completed"),
    )
    .await;
    // RFC 3339 UTC strings of one format sort as times.
    assert!(
        high["started_at"].as_str().unwrap() <= low["started_at"].as_str().unwrap(),
        "high {} low {}",
        high["started_at"],
        low["started_at"]
    );
    assert!(high["finished_at"].as_str().unwrap() <= low["started_at"].as_str().unwrap());
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_request_gets_a_clear_json_error() {
    let mut c = config("errors");
    c.concurrency = 0;
    c.limits.max_body_bytes = 4096;
    c.limits.max_spp = 1000;
    c.limits.max_pixels = 256 * 256;
    c.limits.max_triangles = 50; // the Cornell box has 36
    let (state, router) = start(c).await;
    let spec = spec();
    let camera = json!({"type": "perspective", "from": [0, 0, 3], "to": [0, 0, 0], "fov": 40, "resolution": [32, 32]});
    let quads: Vec<Value> = (0..30).map(|_| json!({"type": "quad"})).collect();
    let cases: Vec<(&str, String, StatusCode, &str, Option<&str>)> = vec![
        ("malformed JSON", "{\"scene\": ".into(), StatusCode::BAD_REQUEST, "malformed_json", None),
        ("not an object", "[1, 2]".into(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", Some("")),
        ("unknown field", json!({"scene": "cornell-box", "setings": {}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", Some("/setings")),
        ("no scene", json!({"settings": {}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", Some("")),
        ("unknown bundled scene", json!({"scene": "teapot"}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "unknown_scene", Some("/scene")),
        ("scene of a wrong type", json!({"scene": 3}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_scene", Some("/scene")),
        ("negative radius", json!({"scene": {"camera": camera, "shapes": [{"type": "quad"}, {"type": "sphere", "center": [0, 0, 0], "radius": -1}]}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_scene", Some("/scene/shapes/1/radius")),
        ("unknown scene key", json!({"scene": {"camera": camera, "shapez": []}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_scene", Some("/scene/shapez")),
        ("unknown settings key", json!({"scene": "cornell-box", "settings": {"spp": 4, "sp": 1}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_settings", Some("/settings/sp")),
        ("spp of a wrong type", json!({"scene": "cornell-box", "settings": {"spp": "many"}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_settings", Some("/settings/spp")),
        ("zero spp", json!({"scene": "cornell-box", "settings": {"spp": 0}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_settings", Some("/settings/spp")),
        ("unknown strategy", json!({"scene": "cornell-box", "settings": {"strategy": "magic"}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_settings", Some("/settings/strategy")),
        ("spp over the limit", json!({"scene": "cornell-box", "settings": {"spp": 5000}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "limit_exceeded", Some("/settings/spp")),
        ("resolution over the limit", json!({"scene": "cornell-box", "settings": {"resolution": [1024, 1024]}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "limit_exceeded", Some("/settings/resolution")),
        ("camera resolution over the limit", json!({"scene": {"camera": {"type": "perspective", "from": [0, 0, 3], "to": [0, 0, 0], "fov": 40, "resolution": [512, 512]}}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "limit_exceeded", Some("/scene/camera/resolution")),
        ("triangles over the limit", json!({"scene": {"camera": camera, "shapes": quads}}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "limit_exceeded", Some("/scene/shapes")),
        ("priority out of range", json!({"scene": "cornell-box", "priority": 1_000_000}).to_string(), StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", Some("/priority")),
        ("body over the limit", json!({"scene": "cornell-box", "pad": "x".repeat(5000)}).to_string(), StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large", None),
    ];
    for (what, body, status, code, path) in cases {
        let (s, _, b) = call(
            &router,
            Request::post("/v1/jobs")
                .header("content-type", "application/json")
                .body(Body::from(body))
                .unwrap(),
        )
        .await;
        let err: Value = serde_json::from_slice(&b).unwrap_or_else(|_| panic!("{what}: not JSON"));
        assert_eq!(s, status, "{what}: {err}");
        assert_eq!(err["error"]["code"], code, "{what}: {err}");
        if let Some(p) = path {
            assert_eq!(err["error"]["path"], p, "{what}: {err}");
        }
        assert!(
            !err["error"]["message"].as_str().unwrap_or("").is_empty(),
            "{what}: {err}"
        );
        check_schema(&spec, "Error", &err);
    }

    let (s, _, b) = call(
        &router,
        Request::post("/v1/jobs")
            .header("content-type", "text/plain")
            .body(Body::from(tiny(2).to_string()))
            .unwrap(),
    )
    .await;
    assert_eq!(
        s,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "{}",
        String::from_utf8_lossy(&b)
    );

    let missing = uuid::Uuid::new_v4();
    let gets: Vec<(String, StatusCode, &str)> = vec![
        (
            format!("/v1/jobs/{missing}"),
            StatusCode::NOT_FOUND,
            "job_not_found",
        ),
        (
            "/v1/jobs/not-a-uuid".into(),
            StatusCode::NOT_FOUND,
            "job_not_found",
        ),
        (
            format!("/v1/jobs/{missing}/image.png"),
            StatusCode::NOT_FOUND,
            "job_not_found",
        ),
        (
            format!("/v1/jobs/{missing}/image.exr"),
            StatusCode::NOT_FOUND,
            "job_not_found",
        ),
        (
            format!("/v1/jobs/{missing}/frames"),
            StatusCode::NOT_FOUND,
            "job_not_found",
        ),
        (
            format!("/v1/jobs/{missing}/events"),
            StatusCode::NOT_FOUND,
            "job_not_found",
        ),
        ("/v1/nothing".into(), StatusCode::NOT_FOUND, "not_found"),
        (
            "/v1/jobs?status=done".into(),
            StatusCode::BAD_REQUEST,
            "invalid_query",
        ),
        (
            "/v1/jobs?limit=0".into(),
            StatusCode::BAD_REQUEST,
            "invalid_query",
        ),
        (
            "/v1/jobs?limit=ten".into(),
            StatusCode::BAD_REQUEST,
            "invalid_query",
        ),
        (
            "/v1/jobs?colour=red".into(),
            StatusCode::BAD_REQUEST,
            "invalid_query",
        ),
    ];
    for (uri, status, code) in gets {
        let (s, err) = get_json(&router, &uri).await;
        assert_eq!(s, status, "{uri}: {err}");
        assert_eq!(err["error"]["code"], code, "{uri}");
        check_schema(&spec, "Error", &err);
    }
    let (_, queued) = post_json(&router, &tiny(2)).await;
    let qid = queued["id"].as_str().unwrap();
    let (s, err) = get_json(&router, &format!("/v1/jobs/{qid}/frames?format=gif")).await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    assert_eq!(err["error"]["code"], "invalid_query");

    let (s, err) = delete(&router, &format!("/v1/jobs/{missing}")).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(err["error"]["code"], "job_not_found");
    for (method, uri) in [
        ("PUT", "/v1/jobs"),
        ("PATCH", "/v1/jobs/x"),
        ("POST", "/healthz"),
        ("DELETE", "/v1/scenes"),
    ] {
        let (s, h, b) = call(
            &router,
            Request::builder()
                .method(method)
                .uri(uri)
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_eq!(s, StatusCode::METHOD_NOT_ALLOWED, "{method} {uri}");
        assert!(h.contains_key("allow"), "{method} {uri}: an Allow header");
        let err: Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(err["error"]["code"], "method_not_allowed");
    }
    // None of it queued anything but the one good job.
    let (_, list) = get_json(&router, "/v1/jobs").await;
    assert_eq!(list["total"], 1);
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_completed_job_cannot_be_canceled_and_warnings_are_reported() {
    let (state, router) = start(config("conflict")).await;
    let (_, a) = post_json(&router, &tiny(2)).await;
    let id = a["id"].as_str().unwrap();
    wait_job(&router, id, status_is("completed")).await;
    let (s, err) = delete(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert_eq!(err["error"]["code"], "not_cancelable");
    // A scene with a point light and a strategy that cannot reach it renders,
    // with a warning.
    let scene = json!({
        "camera": {"type": "perspective", "from": [0, 0, 3], "to": [0, 0, 0], "fov": 40, "resolution": [16, 16]},
        "materials": {"w": {"type": "diffuse", "albedo": 0.5}},
        "shapes": [{"type": "quad", "material": "w"}],
        "lights": [{"type": "point", "position": [0, 0, 1], "intensity": 1}]
    });
    let (s, w) = post_json(
        &router,
        &json!({"scene": scene, "settings": {"spp": 2, "strategy": "bsdf"}}),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{w}");
    assert_eq!(w["scene"], Value::Null);
    let w = wait_job(&router, w["id"].as_str().unwrap(), status_is("completed")).await;
    let warnings = w["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|m| m.as_str().unwrap().contains("point light")),
        "{w}"
    );
    let (s, _) = post_json(&router, &tiny(2)).await;
    assert_eq!(s, StatusCode::CREATED);
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_and_spec_agree_and_service_routes_match_their_schemas() {
    let mut c = config("spec");
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let spec = spec();
    let mut in_spec = std::collections::BTreeSet::new();
    for (path, item) in spec["paths"].as_object().unwrap() {
        for method in ["get", "post", "put", "patch", "delete"] {
            if item.get(method).is_some() {
                in_spec.insert((method.to_uppercase(), path.clone()));
            }
        }
    }
    let in_router: std::collections::BTreeSet<(String, String)> = radiant::server::ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    assert_eq!(
        in_spec, in_router,
        "openapi.yaml and the router list the same operations"
    );

    // Every operation is served by the router: no route-level 404 or 405.
    let (_, job) = post_json(&router, &tiny(2)).await;
    let id = job["id"].as_str().unwrap();
    for (method, path) in &in_router {
        let uri = path.replace("{id}", id);
        let body = if method == "POST" {
            Body::from(tiny(2).to_string())
        } else {
            Body::empty()
        };
        let req = Request::builder()
            .method(method.as_str())
            .uri(&uri)
            .header("content-type", "application/json")
            .body(body)
            .unwrap();
        // Streams of a queued job stay open: only look at the head.
        let resp = tower::ServiceExt::oneshot(router.clone(), req)
            .await
            .unwrap();
        assert_ne!(
            resp.status(),
            StatusCode::METHOD_NOT_ALLOWED,
            "{method} {uri}"
        );
        if resp.status() == StatusCode::NOT_FOUND {
            let b = axum::body::to_bytes(resp.into_body(), usize::MAX)
                .await
                .unwrap();
            let err: Value = serde_json::from_slice(&b).unwrap();
            assert_ne!(
                err["error"]["code"], "not_found",
                "{method} {uri} has no route"
            );
        }
        // Every documented status of the operation is a real one.
        let op = &spec["paths"][path][method.to_lowercase()];
        assert!(op["responses"]
            .as_object()
            .unwrap()
            .keys()
            .all(|k| k.parse::<u16>().is_ok()));
    }

    let (s, scenes) = get_json(&router, "/v1/scenes").await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "SceneList", &scenes);
    let names: Vec<&str> = scenes["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"cornell-box"), "{names:?}");
    let (s, health) = get_json(&router, "/healthz").await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "Health", &health);
    let (s, yaml) = get(&router, "/openapi.yaml").await;
    assert_eq!(s, StatusCode::OK);
    let served: Value = serde_yaml::from_slice(&yaml).unwrap();
    assert_eq!(served, spec);
    let (s, job) = get_json(&router, &format!("/v1/jobs/{id}")).await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "Job", &job);
    assert_eq!(job["status"], "canceled", "the DELETE above canceled it");
    state.shutdown().await;
}
