//! A scene and its glTF file over HTTP: the file is uploaded with
//! `PUT /v1/assets/{path}`, then a job names it; refused paths, sizes and
//! files are clear 4xx errors.

use crate::common::server::*;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::{json, Value};

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/gltf")
            .join(name),
    )
    .unwrap()
}

async fn put(router: &axum::Router, uri: &str, body: Vec<u8>) -> (StatusCode, Value) {
    let req = Request::put(uri)
        .header("content-type", "model/gltf-binary")
        .body(Body::from(body))
        .unwrap();
    let (s, _, b) = call(router, req).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

fn job(file: &str) -> Value {
    json!({
        "scene": {
            "camera": {"type": "perspective", "from": [0.2, 0.1, 5], "to": [0.2, 0.1, 0], "fov": 0.001, "resolution": [4, 4]},
            "shapes": [{"type": "gltf", "file": file}]
        },
        "settings": {"spp": 2, "max_depth": 0}
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_a_glb_then_render_a_scene_that_names_it() {
    let mut c = config("gltf-upload");
    c.limits.max_asset_bytes = 64 * 1024;
    let (state, router) = start(c).await;
    let spec = spec();

    let (s, v) = put(
        &router,
        "/v1/assets/models/emissive.glb",
        fixture("emissive.glb"),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    check_schema(&spec, "Asset", &v);
    assert_eq!(v["path"], "models/emissive.glb");
    assert_eq!(v["bytes"], fixture("emissive.glb").len());
    // Again: replaced.
    let (s, _) = put(
        &router,
        "/v1/assets/models/emissive.glb",
        fixture("emissive.glb"),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let (s, list) = get_json(&router, "/v1/assets").await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec, "AssetList", &list);
    assert_eq!(
        list["assets"],
        json!([{"path": "models/emissive.glb", "bytes": fixture("emissive.glb").len()}])
    );

    let (s, created) = post_json(&router, &job("models/emissive.glb")).await;
    assert_eq!(s, StatusCode::CREATED, "{created}");
    let id = created["id"].as_str().unwrap().to_string();
    let done = wait_job(&router, &id, status_is("completed")).await;
    assert_eq!(done["status"], "completed", "{done}");
    let (s, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    assert_eq!(s, StatusCode::OK);
    let img = radiant::image::decode_exr(&exr).unwrap();
    // Emissive factor [1, 0.5, 0.25] × KHR_materials_emissive_strength 4.
    for p in &img.data {
        for (k, want) in [4.0f32, 2.0, 1.0].into_iter().enumerate() {
            assert!((p[k] - want).abs() <= 1e-5 * want, "{p:?}");
        }
    }
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_uploads_and_bad_references_are_clear_4xx() {
    let mut c = config("gltf-bad");
    c.limits.max_asset_bytes = 4096;
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let spec = spec();
    let err = |v: &Value, code: &str| {
        check_schema(&spec, "Error", v);
        assert_eq!(v["error"]["code"], code, "{v}");
    };

    // Paths that leave the asset folder.
    for uri in [
        "/v1/assets/%2E%2E/escape.glb",
        "/v1/assets/models/%2e%2e/%2e%2e/escape.glb",
        "/v1/assets/%2Fetc%2Fescape.glb",
        "/v1/assets/file:%2F%2F%2Fescape.glb",
        "/v1/assets/models//x.glb",
    ] {
        let (s, v) = put(&router, uri, b"glTF".to_vec()).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{uri}: {v}");
        err(&v, "invalid_asset_path");
        assert!(
            v["error"]["message"].as_str().unwrap().contains("refused"),
            "{v}"
        );
    }
    // Over the size limit.
    let (s, v) = put(&router, "/v1/assets/big.glb", vec![0u8; 5000]).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE, "{v}");
    err(&v, "payload_too_large");
    assert!(
        v["error"]["message"].as_str().unwrap().contains("4096"),
        "{v}"
    );
    // A file where a folder is wanted.
    let (s, _) = put(&router, "/v1/assets/a.glb", fixture("emissive.glb")).await;
    assert_eq!(s, StatusCode::CREATED);
    let (s, v) = put(&router, "/v1/assets/a.glb/b.glb", fixture("emissive.glb")).await;
    assert_eq!(s, StatusCode::CONFLICT, "{v}");
    err(&v, "asset_conflict");

    // Jobs naming files that are refused, missing, or need an extension
    // this renderer lacks: 422 with the pointer of the shape's file.
    let (s, _) = put(
        &router,
        "/v1/assets/draco.glb",
        fixture("draco-required.glb"),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED);
    for (file, code, path, needle) in [
        (
            "../escape.glb",
            "invalid_scene",
            "/scene/shapes/0/file",
            "'..'",
        ),
        (
            "/etc/passwd.glb",
            "invalid_scene",
            "/scene/shapes/0/file",
            "absolute",
        ),
        (
            "file:///etc/passwd.glb",
            "invalid_scene",
            "/scene/shapes/0/file",
            "file: URIs",
        ),
        (
            "missing.glb",
            "invalid_scene",
            "/scene/shapes/0/file",
            "no such file",
        ),
        (
            "draco.glb",
            "unsupported_scene",
            "/scene/shapes/0/file",
            "KHR_draco_mesh_compression",
        ),
    ] {
        let (s, v) = post_json(&router, &job(file)).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{file}: {v}");
        err(&v, code);
        assert_eq!(v["error"]["path"], path, "{file}: {v}");
        let m = v["error"]["message"].as_str().unwrap();
        assert!(m.contains(needle) && m.contains(file), "{file}: {m}");
    }
    let (_, list) = get_json(&router, "/v1/jobs").await;
    assert_eq!(list["total"], 0, "no refused job was queued");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bundled_scene_with_a_gltf_model_renders_without_uploads() {
    // The showcase's model is bundled in the binary, not in the (empty)
    // asset folder.
    let (state, router) = start(config("gltf-bundled")).await;
    let (s, job) = post_json(
        &router,
        &json!({"scene": "showcase", "settings": {"spp": 2, "resolution": [32, 20]}}),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let done = wait_job(&router, &id, |v| {
        v["status"] != "queued" && v["status"] != "running"
    })
    .await;
    assert_eq!(done["status"], "completed", "{done}");
    assert_eq!(done["progress"]["nan_samples"], 0);
    state.shutdown().await;
}
