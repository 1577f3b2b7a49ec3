//! The whole API: every resource's own router, merged, behind the layers
//! that decide who may call (guard, tokens, CORS). Nothing here handles a
//! request itself.

use super::http::{method_not_allowed, not_found};
use super::{
    assets, auth, comparisons, dashboard, guard, hub, jobs, ops, reference, share, streams,
    AppState,
};
use axum::extract::DefaultBodyLimit;
use axum::Router;

/// Every route, as (method, path in OpenAPI's template syntax). A test
/// checks the router and `openapi.yaml` against this list.
pub const ROUTES: &[(&str, &str)] = &[
    ("POST", "/v1/jobs"),
    ("GET", "/v1/jobs"),
    ("GET", "/v1/jobs/{id}"),
    ("DELETE", "/v1/jobs/{id}"),
    ("GET", "/v1/jobs/{id}/image.png"),
    ("GET", "/v1/jobs/{id}/image.exr"),
    ("GET", "/v1/jobs/{id}/frames"),
    ("GET", "/v1/jobs/{id}/events"),
    ("GET", "/v1/jobs/{id}/report"),
    ("GET", "/v1/jobs/{id}/report.svg"),
    ("GET", "/v1/references"),
    ("POST", "/v1/references"),
    ("GET", "/v1/references/{id}"),
    ("POST", "/v1/comparisons"),
    ("GET", "/v1/comparisons/{id}"),
    ("GET", "/v1/comparisons/{id}/report.svg"),
    ("GET", "/v1/scenes"),
    ("GET", "/v1/assets"),
    ("PUT", "/v1/assets/{path}"),
    ("GET", "/healthz"),
    ("GET", "/metrics"),
    ("GET", "/openapi.yaml"),
    // Embedding: the dashboard, one stream of every job, share URLs.
    ("GET", "/"),
    ("GET", "/dashboard.js"),
    ("GET", "/dashboard.css"),
    ("GET", "/v1/events"),
    ("POST", "/v1/events/share"),
    ("POST", "/v1/jobs/{id}/share"),
];

/// The whole API over `state`.
pub fn app(state: AppState) -> Router {
    let body_limit = state.config.limits.max_body_bytes;
    let body_timeout = state.config.conn.body_timeout;
    Router::new()
        .merge(jobs::router())
        .merge(streams::router())
        .merge(reference::router())
        .merge(comparisons::router())
        .merge(assets::router(state.config.limits.max_asset_bytes))
        .merge(share::router())
        .merge(hub::router())
        .merge(ops::router())
        .merge(dashboard::router())
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(body_limit))
        // A body that trickles in slower than this is a 408, not a
        // connection held forever.
        .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
            body_timeout,
        ))
        // Tokens are checked inside CORS, so 401s carry CORS headers too and
        // preflights (which carry no token) are answered first.
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::check,
        ))
        // The Host and Origin checks come before tokens: a refused page
        // learns nothing about them.
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::check,
        ))
        .layer(tower::util::option_layer(state.cors.layer()))
        // No compression layer: it would buffer the frame stream.
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}
