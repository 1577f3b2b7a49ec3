//! Cross-origin access: which other origins' pages may call the API.
//!
//! Off by default (no `Access-Control-Allow-Origin` at all, so a browser
//! keeps other origins' scripts out); `--cors-origin URL` (repeatable) or
//! `RADIANT_CORS_ORIGINS=a,b` lists origins, `*` allows any. Preflights are
//! answered for the API's methods and headers. No cookies are involved
//! (tokens travel in `Authorization` or in share URLs), so credentials are
//! never allowed.

use axum::http::{header, HeaderName, HeaderValue, Method};
use std::time::Duration;
use tower_http::cors::{AllowOrigin, CorsLayer};

/// The parsed `--cors-origin` list.
#[derive(Debug, Clone, Default)]
pub enum Policy {
    /// No cross-origin access.
    #[default]
    None,
    /// Any origin (`*`).
    Any,
    /// These origins, exactly (`scheme://host[:port]`).
    List(Vec<HeaderValue>),
}

impl Policy {
    /// Parses origins as given on the command line; `*` anywhere means any.
    pub fn parse(origins: &[String]) -> anyhow::Result<Policy> {
        let origins: Vec<&str> = origins
            .iter()
            .map(|o| o.trim())
            .filter(|o| !o.is_empty())
            .collect();
        if origins.is_empty() {
            return Ok(Policy::None);
        }
        if origins.contains(&"*") {
            return Ok(Policy::Any);
        }
        let mut list = Vec::new();
        for o in origins {
            let o = o.strip_suffix('/').unwrap_or(o);
            let rest = o
                .strip_prefix("http://")
                .or_else(|| o.strip_prefix("https://"))
                .ok_or_else(|| {
                    anyhow::anyhow!(
                        "CORS origin {o:?} must start with http:// or https:// (like https://dash.example.com)"
                    )
                })?;
            if rest.is_empty() || rest.contains(['/', '?', '#', ' ', '@']) {
                anyhow::bail!(
                    "CORS origin {o:?} must be scheme://host[:port] only, without a path (like https://dash.example.com:8443)"
                );
            }
            list.push(
                HeaderValue::from_str(&o.to_ascii_lowercase()).map_err(|_| {
                    anyhow::anyhow!("CORS origin {o:?} is not a valid header value")
                })?,
            );
        }
        Ok(Policy::List(list))
    }

    /// Whether pages of `origin` may call the API.
    pub fn allows(&self, origin: &str) -> bool {
        match self {
            Policy::None => false,
            Policy::Any => true,
            Policy::List(list) => list
                .iter()
                .any(|o| o.as_bytes().eq_ignore_ascii_case(origin.as_bytes())),
        }
    }

    /// The layer, or None when cross-origin access is off.
    pub fn layer(&self) -> Option<CorsLayer> {
        let origin = match self {
            Policy::None => return None,
            Policy::Any => AllowOrigin::any(),
            Policy::List(list) => AllowOrigin::list(list.clone()),
        };
        Some(
            CorsLayer::new()
                .allow_origin(origin)
                .allow_methods([Method::GET, Method::HEAD, Method::POST, Method::DELETE])
                .allow_headers([
                    header::AUTHORIZATION,
                    header::CONTENT_TYPE,
                    HeaderName::from_static("last-event-id"),
                ])
                .expose_headers([
                    header::LOCATION,
                    header::RETRY_AFTER,
                    header::WWW_AUTHENTICATE,
                    HeaderName::from_static("x-frame-seq"),
                    HeaderName::from_static("x-frame-spp"),
                ])
                .max_age(Duration::from_secs(600)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins_are_checked() {
        let p = |v: &[&str]| Policy::parse(&v.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        assert!(matches!(p(&[]).unwrap(), Policy::None));
        assert!(matches!(p(&["", " "]).unwrap(), Policy::None));
        assert!(matches!(
            p(&["https://a.example", "*"]).unwrap(),
            Policy::Any
        ));
        match p(&["https://A.example:8443/", "http://127.0.0.1:3000"]).unwrap() {
            Policy::List(l) => assert_eq!(l, ["https://a.example:8443", "http://127.0.0.1:3000"]),
            other => panic!("{other:?}"),
        }
        for bad in [
            "a.example",
            "https://",
            "https://a.example/path",
            "ftp://a.example",
        ] {
            assert!(p(&[bad]).is_err(), "{bad}");
        }
    }
}
