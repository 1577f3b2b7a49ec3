//! The contract where the spec and the server used to disagree (issue 15,
//! points 4, 6 and 9, found by schemathesis and by hand), and DELETE's one
//! rule (issue 19): every refusal is a 4xx with the contract's JSON error.

use crate::common::server::*;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::{json, Value};

async fn raw(router: &axum::Router, req: Request<Body>) -> (StatusCode, Value) {
    let (s, _, b) = call(router, req).await;
    let v = serde_json::from_slice(&b)
        .unwrap_or_else(|_| panic!("{s}: not the JSON error: {}", String::from_utf8_lossy(&b)));
    (s, v)
}

fn put(uri: &str, body: &'static [u8]) -> Request<Body> {
    Request::put(uri)
        .header("content-type", "application/octet-stream")
        .body(Body::from(body))
        .unwrap()
}

fn post(uri: &str, body: &str) -> Request<Body> {
    Request::post(uri)
        .header("content-type", "application/json")
        .body(Body::from(body.to_string()))
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn asset_paths_the_file_system_refuses_are_4xx_json() {
    let mut c = config("contract-assets");
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let spec = spec();
    let long = "x".repeat(300);
    for uri in [
        format!("/v1/assets/{long}"),
        format!("/v1/assets/models/{long}.glb"),
        format!("/v1/assets/{}", vec!["abcdefgh"; 200].join("/")),
    ] {
        let (s, e) = raw(&router, put(&uri, b"glTF")).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{uri}: {e}");
        assert_eq!(e["error"]["code"], "invalid_asset_path", "{e}");
        check_schema(&spec, "Error", &e);
    }
    // A name at the limit is fine.
    let ok = format!("/v1/assets/{}", "y".repeat(255));
    let (s, e) = raw(&router, put(&ok, b"glTF")).await;
    assert_eq!(s, StatusCode::CREATED, "{e}");
    // An empty body is no file.
    let (s, e) = raw(&router, put("/v1/assets/empty.glb", b"")).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{e}");
    assert_eq!(e["error"]["code"], "invalid_body");
    let (_, list) = get_json(&router, "/v1/assets").await;
    assert!(!list.to_string().contains("empty.glb"), "{list}");
    state.shutdown().await;
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn asset_writes_do_not_follow_a_linked_folder() {
    let mut c = config("contract-link");
    c.concurrency = 0;
    let assets = c.asset_dir();
    let outside = temp_dir("contract-link-outside");
    let (state, router) = start(c).await;
    std::os::unix::fs::symlink(&outside, assets.join("linked")).unwrap();
    for uri in [
        "/v1/assets/linked/duck.glb",
        "/v1/assets/linked/deeper/duck.glb",
    ] {
        let (s, e) = raw(&router, put(uri, b"glTF")).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{uri}: {e}");
        assert_eq!(e["error"]["code"], "invalid_asset_path");
        assert!(
            e["error"]["message"].as_str().unwrap().contains("link"),
            "{e}"
        );
    }
    assert_eq!(
        std::fs::read_dir(&outside).unwrap().count(),
        0,
        "nothing was written outside the asset folder"
    );
    // A scene cannot read through it either (the reads' rule).
    std::fs::write(outside.join("duck.glb"), b"glTF").unwrap();
    let (s, e) = post_json(
        &router,
        &json!({"scene": {"shapes": [{"type": "gltf", "file": "linked/duck.glb"}]}}),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_spec_and_the_server_agree_where_schemathesis_found_they_did_not() {
    let mut c = config("contract-spec");
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let spec = spec();
    let (_, job) = post_json(&router, &tiny(1)).await;
    let id = job["id"].as_str().unwrap().to_string();

    // ttl_s is an integer in JSON Schema's sense: 246.0 is one; null is
    // the default, and the spec says so.
    for (body, ttl) in [(r#"{"ttl_s": 246.0}"#, 246), (r#"{"ttl_s": null}"#, 3600)] {
        let (s, v) = raw(&router, post(&format!("/v1/jobs/{id}/share"), body)).await;
        assert_eq!(s, StatusCode::OK, "{body}: {v}");
        assert_eq!(v["expires_in_s"], ttl, "{body}");
    }
    let (s, _) = raw(&router, post("/v1/events/share", r#"{"ttl_s": 246.5}"#)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    let share = &spec["components"]["schemas"]["ShareRequest"]["properties"]["ttl_s"]["type"];
    assert!(share.to_string().contains("null"), "{share}");
    // reference: null means none, as the spec says.
    let mut j = tiny(1);
    j["reference"] = Value::Null;
    let (s, v) = post_json(&router, &j).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let r = &spec["components"]["schemas"]["JobRequest"]["properties"]["reference"];
    assert!(r.to_string().contains("null"), "{r}");

    // offset has the maximum the store can take, in the spec and here.
    let max = spec["paths"]["/v1/jobs"]["get"]["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "offset")
        .unwrap()["schema"]["maximum"]
        .as_u64()
        .unwrap();
    assert_eq!(max, i64::MAX as u64);
    let (s, v) = get_json(&router, &format!("/v1/jobs?offset={max}")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let (s, v) = get_json(&router, &format!("/v1/jobs?offset={}", max + 1)).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    assert_eq!(v["error"]["code"], "invalid_query");

    // A path that cannot be decoded is the JSON error, not plain text.
    for uri in [
        "/v1/jobs/%FF%FE",
        "/v1/jobs/%FF/image.png",
        "/v1/assets/%C3%28.glb",
    ] {
        let req = Request::get(uri).body(Body::empty()).unwrap();
        let req = if uri.starts_with("/v1/assets") {
            put(uri, b"glTF")
        } else {
            req
        };
        let (s, e) = raw(&router, req).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{uri}: {e}");
        assert_eq!(e["error"]["code"], "invalid_path", "{uri}");
        check_schema(&spec, "Error", &e);
    }

    // A key given twice is refused wherever it is, with its pointer.
    for (body, path) in [
        (r#"{"scene": "cornell-box", "scene": "furnace"}"#, "/scene"),
        (
            r#"{"scene": "cornell-box", "settings": {"spp": 1, "spp": 100000}}"#,
            "/settings/spp",
        ),
        (
            r#"{"scene": {"shapes": [{"type": "quad", "type": "sphere"}]}}"#,
            "/scene/shapes/0/type",
        ),
    ] {
        let (s, e) = raw(&router, post("/v1/jobs", body)).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {e}");
        assert_eq!(e["error"]["code"], "invalid_request", "{e}");
        assert_eq!(e["error"]["path"], path, "{e}");
    }
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delete_answers_by_one_rule() {
    let (state, router) = start(config("contract-delete")).await;
    // Completed: 409, whatever is asked.
    let (_, done) = post_json(&router, &tiny(1)).await;
    let done = done["id"].as_str().unwrap().to_string();
    wait_job(&router, &done, status_is("completed")).await;
    let (s, e) = delete(&router, &format!("/v1/jobs/{done}")).await;
    assert_eq!(s, StatusCode::CONFLICT, "{e}");
    assert_eq!(e["error"]["code"], "not_cancelable");
    // Running: 200 and canceled; asking again: 200 and still canceled.
    let (_, run) = post_json(&router, &long()).await;
    let run = run["id"].as_str().unwrap().to_string();
    wait_job(&router, &run, status_is("running")).await;
    for _ in 0..2 {
        let (s, v) = delete(&router, &format!("/v1/jobs/{run}")).await;
        assert_eq!(s, StatusCode::OK, "{v}");
        assert_eq!(v["status"], "canceled");
        assert!(
            v["progress"]["eta_s"].is_null(),
            "no ETA once canceled: {v}"
        );
    }
    // The spec says the same.
    let spec = spec();
    let del = &spec["paths"]["/v1/jobs/{id}"]["delete"];
    let text = del["description"].as_str().unwrap();
    assert!(text.contains("One rule") && text.contains("409"), "{text}");
    assert!(del["responses"].get("202").is_some());
    state.shutdown().await;
}
