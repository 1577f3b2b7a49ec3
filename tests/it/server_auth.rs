//! Access tokens, share URLs, CORS and the all-jobs event stream, through
//! the router (no socket).

use crate::common::server::*;

use axum::body::Body;
use axum::http::{header, HeaderMap, Request, StatusCode};
use radiant::server::auth::{unix_now, Resource};
use serde_json::{json, Value};

const TOKEN: &str = "test-token-0123456789";

fn req(method: &str, uri: &str) -> axum::http::request::Builder {
    Request::builder().method(method).uri(uri)
}

fn bearer(method: &str, uri: &str) -> axum::http::request::Builder {
    req(method, uri).header(header::AUTHORIZATION, format!("Bearer {TOKEN}"))
}

/// Checks a refusal: status, the contract's error shape, the challenge.
fn refused(s: StatusCode, h: &HeaderMap, b: &[u8], status: StatusCode, what: &str) -> Value {
    assert_eq!(s, status, "{what}: {}", String::from_utf8_lossy(b));
    let err: Value = serde_json::from_slice(b).unwrap_or_else(|_| panic!("{what}: not JSON"));
    let code = if status == StatusCode::FORBIDDEN {
        "forbidden"
    } else {
        "unauthorized"
    };
    assert_eq!(err["error"]["code"], code, "{what}: {err}");
    assert!(!err["error"]["message"].as_str().unwrap().is_empty());
    check_schema(&spec(), "Error", &err);
    let challenge = h
        .get(header::WWW_AUTHENTICATE)
        .unwrap_or_else(|| panic!("{what}: no WWW-Authenticate"))
        .to_str()
        .unwrap();
    assert!(
        challenge.starts_with("Bearer realm=\"radiant\""),
        "{what}: {challenge}"
    );
    err
}

async fn share(router: &axum::Router, id: &str) -> Value {
    let (s, _, b) = call(
        router,
        bearer("POST", &format!("/v1/jobs/{id}/share"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{}", String::from_utf8_lossy(&b));
    serde_json::from_slice(&b).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bearer_tokens_guard_every_route_but_health_and_the_dashboard() {
    let mut c = config("auth-bearer");
    c.concurrency = 0;
    c.token = Some(TOKEN.into());
    let (state, router) = start(c).await;
    assert!(state.auth_is_on());

    // Share tokens travel in URLs: the dashboard keeps them out of Referer.
    let (_, h, _) = call(&router, req("GET", "/").body(Body::empty()).unwrap()).await;
    assert_eq!(h["referrer-policy"], "no-referrer");
    // Open without a token.
    for uri in [
        "/healthz",
        "/openapi.yaml",
        "/",
        "/dashboard.js",
        "/dashboard.css",
    ] {
        let (s, _) = get(&router, uri).await;
        assert_eq!(s, StatusCode::OK, "{uri} is open");
    }
    // Everything else needs one.
    let id = uuid::Uuid::new_v4();
    let closed = [
        ("GET", "/v1/jobs".to_string()),
        ("POST", "/v1/jobs".to_string()),
        ("GET", format!("/v1/jobs/{id}")),
        ("DELETE", format!("/v1/jobs/{id}")),
        ("GET", format!("/v1/jobs/{id}/image.png")),
        ("GET", format!("/v1/jobs/{id}/frames")),
        ("GET", format!("/v1/jobs/{id}/events")),
        ("POST", format!("/v1/jobs/{id}/share")),
        ("GET", "/v1/events".to_string()),
        ("POST", "/v1/events/share".to_string()),
        ("GET", "/v1/scenes".to_string()),
        ("GET", "/metrics".to_string()),
        ("GET", "/v1/nothing".to_string()),
    ];
    for (m, uri) in &closed {
        let (s, h, b) = call(&router, req(m, uri).body(Body::empty()).unwrap()).await;
        let err = refused(
            s,
            &h,
            &b,
            StatusCode::UNAUTHORIZED,
            &format!("{m} {uri} without a token"),
        );
        assert!(err["error"]["message"].as_str().unwrap().contains("Bearer"));
        assert_eq!(h[header::WWW_AUTHENTICATE], "Bearer realm=\"radiant\"");
    }
    // A wrong token, another scheme, an empty one.
    for value in [
        "Bearer not-the-token-at-all",
        &format!("Bearer {TOKEN}x"),
        &format!("Basic {TOKEN}"),
        "Bearer ",
        TOKEN,
    ] {
        let (s, h, b) = call(
            &router,
            req("GET", "/v1/jobs")
                .header(header::AUTHORIZATION, value)
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        refused(s, &h, &b, StatusCode::UNAUTHORIZED, value);
        assert!(h[header::WWW_AUTHENTICATE]
            .to_str()
            .unwrap()
            .contains("error="));
    }
    // The right one opens everything; the scheme is case-insensitive.
    let (s, _, b) = call(
        &router,
        bearer("POST", "/v1/jobs")
            .header("content-type", "application/json")
            .body(Body::from(tiny(2).to_string()))
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{}", String::from_utf8_lossy(&b));
    let (s, _, _) = call(
        &router,
        req("GET", "/v1/jobs")
            .header(header::AUTHORIZATION, format!("bearer {TOKEN}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let (s, _, _) = call(
        &router,
        bearer("GET", "/metrics").body(Body::empty()).unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn share_tokens_open_one_job_for_reading_until_they_expire() {
    let mut c = config("auth-share");
    c.token = Some(TOKEN.into());
    let (state, router) = start(c).await;
    let post = |body: Value| {
        bearer("POST", "/v1/jobs")
            .header("content-type", "application/json")
            .body(Body::from(body.to_string()))
            .unwrap()
    };
    let (_, _, a) = call(&router, post(tiny(4))).await;
    let a: Value = serde_json::from_slice(&a).unwrap();
    let a = a["id"].as_str().unwrap().to_string();
    let (_, _, b) = call(&router, post(tiny(4))).await;
    let b: Value = serde_json::from_slice(&b).unwrap();
    let b = b["id"].as_str().unwrap().to_string();
    for id in [&a, &b] {
        for _ in 0..3000 {
            let (_, _, v) = call(
                &router,
                bearer("GET", &format!("/v1/jobs/{id}"))
                    .body(Body::empty())
                    .unwrap(),
            )
            .await;
            let v: Value = serde_json::from_slice(&v).unwrap();
            if v["status"] == "completed" {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
    }

    let sh = share(&router, &a).await;
    check_schema(&spec(), "JobShare", &sh);
    assert_eq!(sh["scope"], "read");
    assert_eq!(sh["expires_in_s"], 3600);
    let token = sh["token"].as_str().unwrap().to_string();
    // Every read URL of the job opens with it, with no header.
    for key in [
        "job",
        "image_png",
        "image_exr",
        "frames",
        "events",
        "report",
        "report_svg",
    ] {
        let uri = sh["urls"][key].as_str().unwrap();
        assert!(uri.starts_with(&format!("/v1/jobs/{a}")), "{uri}");
        let (s, h, body) = call(&router, req("GET", uri).body(Body::empty()).unwrap()).await;
        if key == "frames" || key == "events" {
            // Streams tell proxies not to buffer them.
            assert_eq!(h["x-accel-buffering"], "no", "{key}");
        }
        assert_eq!(
            s,
            StatusCode::OK,
            "{key} {uri}: {}",
            String::from_utf8_lossy(&body)
        );
    }
    // The token is taken out of the query: other parameters still work and
    // still are checked.
    let (s, _, body) = call(
        &router,
        req(
            "GET",
            &format!("/v1/jobs/{a}/frames?format=exr&token={token}"),
        )
        .body(Body::empty())
        .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert!(body.windows(4).any(|w| w == EXR_MAGIC));
    let (s, _, _) = call(
        &router,
        req(
            "GET",
            &format!("/v1/jobs/{a}/frames?token={token}&format=gif"),
        )
        .body(Body::empty())
        .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::BAD_REQUEST);

    // Not another job, not the job list, not the events of every job.
    for uri in [
        format!("/v1/jobs/{b}/image.png?token={token}"),
        format!("/v1/jobs/{b}?token={token}"),
        format!("/v1/jobs?token={token}"),
        format!("/v1/events?token={token}"),
        format!("/metrics?token={token}"),
    ] {
        let (s, h, body) = call(&router, req("GET", &uri).body(Body::empty()).unwrap()).await;
        refused(s, &h, &body, StatusCode::UNAUTHORIZED, &uri);
    }
    // Read-only: no cancel, no new share, no submit.
    for (m, uri) in [
        ("DELETE", format!("/v1/jobs/{a}?token={token}")),
        ("POST", format!("/v1/jobs/{a}/share?token={token}")),
    ] {
        let (s, h, body) = call(&router, req(m, &uri).body(Body::empty()).unwrap()).await;
        let err = refused(s, &h, &body, StatusCode::FORBIDDEN, &format!("{m} {uri}"));
        assert!(err["error"]["message"]
            .as_str()
            .unwrap()
            .contains("read-only"));
        assert!(h[header::WWW_AUTHENTICATE]
            .to_str()
            .unwrap()
            .contains("insufficient_scope"));
    }
    let (s, h, body) = call(
        &router,
        req("POST", &format!("/v1/jobs?token={token}"))
            .header("content-type", "application/json")
            .body(Body::from(tiny(2).to_string()))
            .unwrap(),
    )
    .await;
    refused(
        s,
        &h,
        &body,
        StatusCode::UNAUTHORIZED,
        "POST /v1/jobs with a share token",
    );

    // Expired, tampered, signed by another server, garbage.
    let id: uuid::Uuid = a.parse().unwrap();
    let expired = state.share_token(Resource::Job(id), unix_now() - 1);
    let (s, h, body) = call(
        &router,
        req("GET", &format!("/v1/jobs/{a}/image.png?token={expired}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    let err = refused(s, &h, &body, StatusCode::UNAUTHORIZED, "expired");
    assert!(
        err["error"]["message"]
            .as_str()
            .unwrap()
            .contains("expired"),
        "{err}"
    );
    let tampered = token.replace(&a, &b);
    let longer = {
        let parts: Vec<&str> = token.split('.').collect();
        let exp: u64 = parts[3].parse().unwrap();
        token.replace(&format!(".{exp}."), &format!(".{}.", exp + 100000))
    };
    let mut other_cfg = config("auth-share-other");
    other_cfg.concurrency = 0;
    other_cfg.token = Some("another-token-0123456789".into());
    let (other, _) = start(other_cfg).await;
    let foreign = other.share_token(Resource::Job(id), unix_now() + 600);
    other.shutdown().await;
    for (what, t) in [
        ("tampered job", tampered),
        ("tampered expiry", longer),
        ("another server's", foreign),
        ("garbage", "v1.nope".to_string()),
        ("empty", String::new()),
    ] {
        let (s, h, body) = call(
            &router,
            req("GET", &format!("/v1/jobs/{b}/image.png?token={t}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        refused(s, &h, &body, StatusCode::UNAUTHORIZED, what);
    }
    // A wrong bearer token is not rescued by a good share token.
    let (s, h, body) = call(
        &router,
        req("GET", &format!("/v1/jobs/{a}?token={token}"))
            .header(header::AUTHORIZATION, "Bearer wrong-wrong-wrong-wrong")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    refused(
        s,
        &h,
        &body,
        StatusCode::UNAUTHORIZED,
        "wrong bearer, good share",
    );

    // TTLs are checked; a missing job has no share.
    for (body, status) in [
        (json!({"ttl_s": 0}), StatusCode::UNPROCESSABLE_ENTITY),
        (
            json!({"ttl_s": 10_000_000}),
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        (json!({"ttl": 5}), StatusCode::UNPROCESSABLE_ENTITY),
        (json!("x"), StatusCode::UNPROCESSABLE_ENTITY),
    ] {
        let (s, _, e) = call(
            &router,
            bearer("POST", &format!("/v1/jobs/{a}/share"))
                .header("content-type", "application/json")
                .body(Body::from(body.to_string()))
                .unwrap(),
        )
        .await;
        assert_eq!(s, status, "{body}: {}", String::from_utf8_lossy(&e));
        check_schema(&spec(), "Error", &serde_json::from_slice(&e).unwrap());
    }
    let (s, _, _) = call(
        &router,
        bearer("POST", &format!("/v1/jobs/{a}/share"))
            .header("content-type", "application/json")
            .body(Body::from("{\"ttl_s\": "))
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    // A body needs its Content-Type (a page could send one without a
    // preflight otherwise); an empty body needs none.
    let (s, _, e) = call(
        &router,
        bearer("POST", &format!("/v1/jobs/{a}/share"))
            .body(Body::from(json!({"ttl_s": 60}).to_string()))
            .unwrap(),
    )
    .await;
    assert_eq!(
        s,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "{}",
        String::from_utf8_lossy(&e)
    );
    let (s, _, e) = call(
        &router,
        bearer("POST", &format!("/v1/jobs/{a}/share"))
            .header("content-type", "application/json")
            .body(Body::from(json!({"ttl_s": 60}).to_string()))
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(
        serde_json::from_slice::<Value>(&e).unwrap()["expires_in_s"],
        60
    );
    let missing = uuid::Uuid::new_v4();
    let (s, _, _) = call(
        &router,
        bearer("POST", &format!("/v1/jobs/{missing}/share"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    // The events share opens /v1/events only.
    let (s, _, e) = call(
        &router,
        bearer("POST", "/v1/events/share")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let es: Value = serde_json::from_slice(&e).unwrap();
    check_schema(&spec(), "EventsShare", &es);
    let et = es["token"].as_str().unwrap();
    let resp = tower::ServiceExt::oneshot(
        router.clone(),
        req("GET", es["url"].as_str().unwrap())
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(resp.headers()["content-type"], "text/event-stream");
    drop(resp);
    let (s, h, body) = call(
        &router,
        req("GET", &format!("/v1/jobs/{a}?token={et}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    refused(
        s,
        &h,
        &body,
        StatusCode::UNAUTHORIZED,
        "events token on a job",
    );
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_tokens_off_everything_is_open_and_share_urls_still_work() {
    let mut c = config("auth-off");
    c.concurrency = 0;
    let (state, router) = start(c).await;
    assert!(!state.auth_is_on());
    let (s, job) = post_json(&router, &tiny(2)).await;
    assert_eq!(s, StatusCode::CREATED);
    let id = job["id"].as_str().unwrap();
    let sh = share(&router, id).await;
    let (s, v) = get_json(&router, sh["urls"]["job"].as_str().unwrap()).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["id"], id);
    // A bad token is not a reason to refuse when nothing is guarded.
    let (s, _) = get_json(&router, &format!("/v1/jobs/{id}?token=whatever")).await;
    assert_eq!(s, StatusCode::OK);
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn short_tokens_and_bad_origins_are_refused_at_start() {
    let mut c = config("auth-short");
    c.token = Some("short".into());
    let e = radiant::server::start(c).await.err().expect("refused");
    assert!(e.to_string().contains("at least 16"), "{e}");
    let mut c = config("cors-bad");
    c.cors_origins = vec!["https://dash.example.com/path".into()];
    let e = radiant::server::start(c).await.err().expect("refused");
    assert!(e.to_string().contains("without a path"), "{e}");
}

async fn preflight(router: &axum::Router, origin: &str, method: &str, headers: &str) -> HeaderMap {
    let (s, h, _) = call(
        router,
        req("OPTIONS", "/v1/jobs")
            .header(header::ORIGIN, origin)
            .header("access-control-request-method", method)
            .header("access-control-request-headers", headers)
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert!(s.is_success(), "preflight answered: {s}");
    h
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_allows_listed_origins_only() {
    let allowed = "http://dash.example.com:3000";
    let mut c = config("cors-list");
    c.concurrency = 0;
    c.token = Some(TOKEN.into());
    c.cors_origins = vec![allowed.into(), "https://other.example".into()];
    let (state, router) = start(c).await;

    // Preflight for a POST with a token and JSON, and for a DELETE.
    let h = preflight(&router, allowed, "POST", "authorization,content-type").await;
    assert_eq!(h["access-control-allow-origin"], allowed);
    let methods = h["access-control-allow-methods"]
        .to_str()
        .unwrap()
        .to_ascii_uppercase();
    for m in ["GET", "POST", "DELETE"] {
        assert!(methods.contains(m), "{methods}");
    }
    let hdrs = h["access-control-allow-headers"]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    assert!(
        hdrs.contains("authorization") && hdrs.contains("content-type"),
        "{hdrs}"
    );
    assert!(h.contains_key("access-control-max-age"));
    assert!(!h.contains_key("access-control-allow-credentials"));
    let h = preflight(&router, allowed, "DELETE", "authorization").await;
    assert_eq!(h["access-control-allow-origin"], allowed);

    // Real requests: the allowed origin is echoed, with Vary; the 401 of a
    // request without a token carries it too, so the page can read it.
    let (s, h, _) = call(
        &router,
        bearer("GET", "/v1/jobs")
            .header(header::ORIGIN, allowed)
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(h["access-control-allow-origin"], allowed);
    assert!(h.get_all(header::VARY).iter().any(|v| v
        .to_str()
        .unwrap()
        .to_ascii_lowercase()
        .contains("origin")));
    let (s, h, _) = call(
        &router,
        req("GET", "/v1/jobs")
            .header(header::ORIGIN, allowed)
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert_eq!(h["access-control-allow-origin"], allowed);
    let exposed = h["access-control-expose-headers"]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    assert!(
        exposed.contains("www-authenticate") && exposed.contains("location"),
        "{exposed}"
    );

    // Another origin gets no CORS headers at all: the browser refuses.
    for origin in [
        "http://evil.example",
        "http://dash.example.com:3001",
        "null",
    ] {
        let h = preflight(&router, origin, "POST", "authorization,content-type").await;
        assert!(
            !h.contains_key("access-control-allow-origin"),
            "{origin}: {h:?}"
        );
        let (_, h, _) = call(
            &router,
            bearer("GET", "/v1/jobs")
                .header(header::ORIGIN, origin)
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert!(!h.contains_key("access-control-allow-origin"), "{origin}");
    }
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_is_off_by_default_and_star_allows_any() {
    let mut c = config("cors-off");
    c.concurrency = 0;
    let (state, router) = start(c).await;
    let (s, h, _) = call(
        &router,
        req("OPTIONS", "/v1/jobs")
            .header(header::ORIGIN, "http://a.example")
            .header("access-control-request-method", "POST")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert!(!h.contains_key("access-control-allow-origin"), "{s} {h:?}");
    let (_, h, _) = call(
        &router,
        req("GET", "/v1/jobs")
            .header(header::ORIGIN, "http://a.example")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert!(!h.contains_key("access-control-allow-origin"));
    state.shutdown().await;

    let mut c = config("cors-any");
    c.concurrency = 0;
    c.cors_origins = vec!["*".into()];
    let (state, router) = start(c).await;
    let h = preflight(
        &router,
        "http://anything.example",
        "POST",
        "authorization,content-type",
    )
    .await;
    assert_eq!(h["access-control-allow-origin"], "*");
    let (_, h, _) = call(
        &router,
        req("GET", "/healthz")
            .header(header::ORIGIN, "http://b.example")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(h["access-control-allow-origin"], "*");
    state.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_event_stream_follows_every_job() {
    use futures::StreamExt;
    let (state, router) = start(config("all-events")).await;
    let spec = spec();
    let resp = tower::ServiceExt::oneshot(
        router.clone(),
        req("GET", "/v1/events").body(Body::empty()).unwrap(),
    )
    .await
    .unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(resp.headers()["content-type"], "text/event-stream");
    assert_eq!(resp.headers()["x-accel-buffering"], "no");
    let mut body = resp.into_body().into_data_stream();
    let (_, a) = post_json(&router, &tiny(2000)).await;
    let (_, b) = post_json(&router, &tiny(2000)).await;
    let ids = [a["id"].as_str().unwrap(), b["id"].as_str().unwrap()];
    let mut text = String::new();
    let mut done = std::collections::HashSet::new();
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(60);
    while done.len() < 2 {
        let chunk = tokio::time::timeout_at(deadline, body.next())
            .await
            .expect("both jobs finish within a minute")
            .expect("the stream stays open")
            .unwrap();
        text.push_str(std::str::from_utf8(&chunk).unwrap());
        for block in text.split("\n\n") {
            if block.starts_with("event: status") && block.contains("\"completed\"") {
                for id in ids {
                    if block.contains(id) {
                        done.insert(id);
                    }
                }
            }
        }
    }
    let events: Vec<(String, Value)> = text
        .split("\n\n")
        .filter_map(|block| {
            let name = block.lines().find_map(|l| l.strip_prefix("event: "))?;
            let data = block.lines().find_map(|l| l.strip_prefix("data: "))?;
            Some((name.to_string(), serde_json::from_str(data).ok()?))
        })
        .collect();
    assert_eq!(events[0].0, "snapshot", "{text}");
    check_schema(&spec, "Snapshot", &events[0].1);
    for id in ids {
        let of: Vec<&(String, Value)> = events.iter().filter(|(_, v)| v["id"] == id).collect();
        let names: Vec<&str> = of.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names.first(), Some(&"status"), "{id}: {names:?}");
        assert_eq!(of[0].1["status"], "queued");
        assert!(names.contains(&"progress"), "{id}: {names:?}");
        let statuses: Vec<&Value> = of
            .iter()
            .filter(|(n, _)| n == "status")
            .map(|(_, v)| &v["status"])
            .collect();
        assert_eq!(
            statuses.last().unwrap().as_str(),
            Some("completed"),
            "{statuses:?}"
        );
        for (n, v) in &of {
            match n.as_str() {
                "status" => check_schema(&spec, "Job", v),
                "progress" => check_schema(&spec, "ProgressEvent", v),
                other => panic!("unexpected event {other}"),
            }
        }
    }
    // A new client's snapshot holds only unfinished jobs.
    let (_, q) = post_json(&router, &long()).await;
    let resp = tower::ServiceExt::oneshot(
        router.clone(),
        req("GET", "/v1/events").body(Body::empty()).unwrap(),
    )
    .await
    .unwrap();
    let mut body = resp.into_body().into_data_stream();
    let first = String::from_utf8(body.next().await.unwrap().unwrap().to_vec()).unwrap();
    assert!(first.starts_with("event: snapshot"), "{first}");
    assert!(first.contains(q["id"].as_str().unwrap()));
    assert!(!first.contains(ids[0]));
    delete(&router, &format!("/v1/jobs/{}", q["id"].as_str().unwrap())).await;
    // Shutdown ends the stream.
    state.begin_shutdown();
    while let Some(c) = body.next().await {
        c.unwrap();
    }
    state.shutdown().await;
}

#[test]
fn every_operation_the_tokens_guard_says_so_in_the_spec() {
    // An operation is open only if the spec says `security: []`; every
    // other one must document its 401.
    let spec = spec();
    let mut missing = Vec::new();
    for (path, ops) in spec["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            if method == "parameters" || op["security"] == json!([]) {
                continue;
            }
            if op["responses"].get("401").is_none() {
                missing.push(format!("{method} {path}"));
            }
        }
    }
    assert!(missing.is_empty(), "no 401 documented: {missing:?}");
}
