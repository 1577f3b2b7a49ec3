//! Who may knock, whatever the token: two checks in front of every route.
//!
//! - **Host.** A server on a loopback address without tokens trusts the
//!   machine it runs on. A web page can still reach it by DNS rebinding (a
//!   name of the attacker's that resolves to 127.0.0.1), but its requests
//!   then carry that name as `Host`. So there, a `Host` other than a
//!   loopback address, `localhost` (or `*.localhost`) or an
//!   `--allowed-host` is refused (403 `host_not_allowed`).
//! - **Origin.** A request that changes something (any method but GET,
//!   HEAD, OPTIONS) sent by a web page of another origin is refused (403
//!   `cross_origin`) unless `--cors-origin` allows that origin. Browsers
//!   send `Origin` on every such request, so a page cannot hide it; other
//!   clients send none and are not affected.

use super::error::ApiError;
use super::AppState;
use axum::extract::{Request, State};
use axum::http::{header, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// The host part of a `Host` header (`name`, `1.2.3.4`, `[::1]`), without
/// the port, lowercased.
fn host_of(authority: &str) -> String {
    let a = authority.trim();
    let host = if let Some(rest) = a.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        a.rsplit_once(':').map_or(a, |(h, port)| {
            if port.chars().all(|c| c.is_ascii_digit()) {
                h
            } else {
                a
            }
        })
    };
    host.trim_end_matches('.').to_ascii_lowercase()
}

/// Whether `host` (from [`host_of`]) names this machine's loopback, or is
/// one of `allowed`.
pub fn host_allowed(host: &str, allowed: &[String]) -> bool {
    if host == "localhost" || host.ends_with(".localhost") {
        return true;
    }
    if let Ok(ip) = host.parse::<std::net::IpAddr>() {
        return ip.is_loopback();
    }
    allowed
        .iter()
        .any(|a| host_of(a) == host || a.trim().eq_ignore_ascii_case(host))
}

fn changes_state(m: &Method) -> bool {
    !matches!(*m, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// The middleware.
pub async fn check(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .map(str::to_string);
    if state.config.host_check {
        if let Some(h) = &host {
            let name = host_of(h);
            if !host_allowed(&name, &state.config.allowed_hosts) {
                return ApiError::Refused {
                    code: "host_not_allowed",
                    message: format!(
                        "this server listens on loopback without tokens and answers only to loopback names, not Host {name:?} (add it with --allowed-host, or turn tokens on)"
                    ),
                }
                .into_response();
            }
        }
    }
    if changes_state(req.method()) {
        if let Some(origin) = req.headers().get(header::ORIGIN) {
            let origin = origin.to_str().unwrap_or("").trim();
            let same = host.as_deref().is_some_and(|h| {
                origin
                    .split_once("://")
                    .is_some_and(|(_, auth)| auth.eq_ignore_ascii_case(h.trim()))
            });
            if !same && !state.cors.allows(origin) {
                return ApiError::Refused {
                    code: "cross_origin",
                    message: format!(
                        "a page of {origin:?} may not {} here: allow its origin with --cors-origin",
                        req.method()
                    ),
                }
                .into_response();
            }
        }
    }
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_names_pass_and_others_do_not() {
        for h in [
            "localhost:8080",
            "LOCALHOST",
            "127.0.0.1:9",
            "127.5.6.7",
            "[::1]:8080",
            "app.localhost:1",
            "localhost.",
        ] {
            assert!(host_allowed(&host_of(h), &[]), "{h}");
        }
        for h in [
            "evil.example:8080",
            "10.0.0.1",
            "[::2]",
            "localhost.evil.example",
            "127.0.0.1.nip.io",
        ] {
            assert!(!host_allowed(&host_of(h), &[]), "{h}");
        }
        let allowed = vec!["render.lan".to_string()];
        assert!(host_allowed(&host_of("render.lan:8080"), &allowed));
        assert!(!host_allowed(&host_of("other.lan"), &allowed));
    }
}
