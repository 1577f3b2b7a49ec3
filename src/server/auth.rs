//! Access tokens.
//!
//! Two kinds of credential, checked by one middleware in front of every
//! route:
//!
//! - the **access token**, sent by API clients as `Authorization: Bearer
//!   TOKEN`: it opens everything;
//! - **share tokens**, for URLs that a browser loads without headers
//!   (`<img src>`, `EventSource`): `?token=v1.RESOURCE.read.EXPIRY.MAC`, where
//!   RESOURCE is a job id (opening every `GET` under `/v1/jobs/{id}`) or
//!   `events` (opening `GET /v1/events`), EXPIRY is in Unix seconds and MAC
//!   is HMAC-SHA256 over the rest. They are minted by `POST
//!   /v1/jobs/{id}/share` and `POST /v1/events/share`, are read-only, and
//!   open nothing else.
//!
//! The share key is derived from the access token, so share URLs survive a
//! restart with the same token, and changing the token revokes them all.
//! With tokens off every route is open; share tokens are still minted (with
//! a key of this run) and accepted, so a page needs no other code path.
//!
//! `GET /healthz`, the dashboard's own files and `/openapi.yaml` are always
//! open: the dashboard has to load before it can ask for the token. The
//! routes that mint share tokens are in `share.rs`.

use super::error::ApiError;
use super::AppState;
use axum::extract::{Request, State};
use axum::http::{header, Method, Uri};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};
use std::time::{SystemTime, UNIX_EPOCH};
use subtle::ConstantTimeEq;
use uuid::Uuid;

type HmacSha256 = Hmac<Sha256>;

/// The query parameter that carries a share token.
pub const TOKEN_PARAM: &str = "token";
/// Shortest access token accepted in the configuration.
pub const MIN_TOKEN_LEN: usize = 16;
/// Default and longest lifetime of a share token.
pub const DEFAULT_TTL_S: u64 = 3600;
pub const MAX_TTL_S: u64 = 7 * 24 * 3600;

/// When the API asks for a token (`radiant serve --auth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AuthMode {
    /// On when a token is configured or the address is not a loopback one.
    Auto,
    /// Always on (a token is generated and printed if none is configured).
    On,
    /// Off even on a public address (e.g. behind a proxy that authenticates).
    Off,
}

/// What a share token opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resource {
    /// Every `GET` under `/v1/jobs/{id}`.
    Job(Uuid),
    /// `GET /v1/events`, the stream of every job.
    Events,
}

impl Resource {
    fn as_string(self) -> String {
        match self {
            Resource::Job(id) => id.to_string(),
            Resource::Events => "events".into(),
        }
    }

    fn parse(s: &str) -> Option<Resource> {
        if s == "events" {
            Some(Resource::Events)
        } else {
            s.parse().ok().map(Resource::Job)
        }
    }

    /// Whether a request for `path` is within this resource.
    fn covers(self, path: &str) -> bool {
        match self {
            Resource::Job(id) => {
                let prefix = format!("/v1/jobs/{id}");
                path == prefix
                    || path
                        .strip_prefix(&prefix)
                        .is_some_and(|rest| rest.starts_with('/'))
            }
            Resource::Events => path == "/v1/events",
        }
    }
}

/// The server's credentials.
pub struct Auth {
    /// SHA-256 of the access token; None when tokens are off.
    bearer: Option<[u8; 32]>,
    /// The key share tokens are signed with.
    key: [u8; 32],
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Auth")
            .field("on", &self.bearer.is_some())
            .finish_non_exhaustive()
    }
}

fn sha256(b: &[u8]) -> [u8; 32] {
    Sha256::digest(b).into()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) || !s.is_ascii() {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

/// Seconds since the Unix epoch.
pub fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// A random token: 32 bytes from the OS, in hex.
pub fn generate_token() -> anyhow::Result<String> {
    let mut b = [0u8; 32];
    getrandom::fill(&mut b).map_err(|e| anyhow::anyhow!("no random numbers from the OS: {e}"))?;
    Ok(hex(&b))
}

/// Why a share token was refused.
#[derive(Debug, PartialEq, Eq)]
pub enum Refusal {
    Malformed,
    BadSignature,
    Expired,
}

impl Auth {
    /// `token`: the access token, or None for no tokens.
    pub fn new(token: Option<&str>) -> anyhow::Result<Auth> {
        match token {
            Some(t) => {
                let mut mac = HmacSha256::new_from_slice(t.as_bytes())
                    .map_err(|e| anyhow::anyhow!("cannot key HMAC: {e}"))?;
                mac.update(b"radiant share key v1");
                Ok(Auth {
                    bearer: Some(sha256(t.as_bytes())),
                    key: mac.finalize().into_bytes().into(),
                })
            }
            None => {
                let mut key = [0u8; 32];
                getrandom::fill(&mut key)
                    .map_err(|e| anyhow::anyhow!("no random numbers from the OS: {e}"))?;
                Ok(Auth { bearer: None, key })
            }
        }
    }

    /// Whether requests need a token.
    pub fn is_on(&self) -> bool {
        self.bearer.is_some()
    }

    fn mac(&self, resource: &str, scope: &str, expires: u64) -> HmacSha256 {
        // HMAC takes a key of any length: this cannot fail.
        let mut mac = HmacSha256::new_from_slice(&self.key).expect("HMAC takes any key length");
        mac.update(format!("radiant-share\0v1\0{resource}\0{scope}\0{expires}").as_bytes());
        mac
    }

    /// A read-only share token for `resource`, valid until `expires` (Unix
    /// seconds).
    pub fn sign(&self, resource: Resource, expires: u64) -> String {
        let r = resource.as_string();
        let sig = self.mac(&r, "read", expires).finalize().into_bytes();
        format!("v1.{r}.read.{expires}.{}", hex(&sig))
    }

    /// Checks a share token's signature and expiry (in constant time for
    /// the signature); returns what it opens.
    pub fn verify(&self, token: &str, now: u64) -> Result<Resource, Refusal> {
        let parts: Vec<&str> = token.split('.').collect();
        let [version, resource, scope, expires, sig] = parts[..] else {
            return Err(Refusal::Malformed);
        };
        if version != "v1" || scope != "read" {
            return Err(Refusal::Malformed);
        }
        let resource_v = Resource::parse(resource).ok_or(Refusal::Malformed)?;
        let expires_v: u64 = expires.parse().map_err(|_| Refusal::Malformed)?;
        let sig = unhex(sig).ok_or(Refusal::Malformed)?;
        self.mac(resource, scope, expires_v)
            .verify_slice(&sig)
            .map_err(|_| Refusal::BadSignature)?;
        if expires_v <= now {
            return Err(Refusal::Expired);
        }
        Ok(resource_v)
    }

    fn bearer_ok(&self, presented: &str) -> bool {
        match &self.bearer {
            // Hashing first makes the comparison independent of length too.
            Some(h) => bool::from(sha256(presented.as_bytes()).ct_eq(h)),
            None => true,
        }
    }
}

/// Paths that never need a token.
fn is_open(method: &Method, path: &str) -> bool {
    (method == Method::GET || method == Method::HEAD)
        && matches!(
            path,
            "/healthz" | "/openapi.yaml" | "/" | "/dashboard.js" | "/dashboard.css"
        )
}

/// Takes every `token` parameter out of a URI: (the first token, the URI
/// without them). Handlers never see it (their queries refuse unknown keys).
fn take_token(uri: &Uri) -> (Option<String>, Option<Uri>) {
    let Some(q) = uri.query() else {
        return (None, None);
    };
    let mut token = None;
    let mut rest = Vec::new();
    let mut found = false;
    for pair in q.split('&') {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        if k == TOKEN_PARAM {
            found = true;
            if token.is_none() {
                token = Some(v.to_string());
            }
        } else {
            rest.push(pair);
        }
    }
    if !found {
        return (None, None);
    }
    let pq = if rest.is_empty() {
        uri.path().to_string()
    } else {
        format!("{}?{}", uri.path(), rest.join("&"))
    };
    let mut parts = uri.clone().into_parts();
    parts.path_and_query = pq.parse().ok();
    (token, Uri::from_parts(parts).ok())
}

fn unauthorized(message: impl Into<String>, error: Option<&str>) -> Response {
    let message = message.into();
    let challenge = match error {
        Some(e) => format!(
            "Bearer realm=\"radiant\", error=\"{e}\", error_description=\"{}\"",
            message.replace(['"', '\\'], "'")
        ),
        None => "Bearer realm=\"radiant\"".to_string(),
    };
    ApiError::Unauthorized { message, challenge }.into_response()
}

/// The middleware: strips `?token=`, then lets the request through or
/// answers 401/403.
pub async fn check(State(state): State<AppState>, mut req: Request, next: Next) -> Response {
    let (share, stripped) = take_token(req.uri());
    if let Some(uri) = stripped {
        *req.uri_mut() = uri;
    }
    let auth = &state.auth;
    if !auth.is_on() || is_open(req.method(), req.uri().path()) {
        return next.run(req).await;
    }
    if let Some(h) = req.headers().get(header::AUTHORIZATION) {
        let presented = h
            .to_str()
            .ok()
            .and_then(|v| {
                let (scheme, rest) = v.trim().split_once(' ')?;
                scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
            })
            .filter(|t| !t.is_empty());
        return match presented {
            Some(t) if auth.bearer_ok(t) => next.run(req).await,
            Some(_) => unauthorized("the access token is wrong", Some("invalid_token")),
            None => unauthorized(
                "the Authorization header must be \"Bearer TOKEN\"",
                Some("invalid_request"),
            ),
        };
    }
    let Some(share) = share else {
        return unauthorized(
            "this server needs an access token: send \"Authorization: Bearer TOKEN\", \
             or use a share URL (?token=) for a job's images and streams",
            None,
        );
    };
    let resource = match auth.verify(&share, unix_now()) {
        Ok(r) => r,
        Err(Refusal::Expired) => {
            return unauthorized(
                "the share token has expired: ask for a new one",
                Some("invalid_token"),
            )
        }
        Err(Refusal::BadSignature) | Err(Refusal::Malformed) => {
            return unauthorized("the share token is not valid", Some("invalid_token"))
        }
    };
    let path = req.uri().path();
    if !resource.covers(path) {
        let what = match resource {
            Resource::Job(id) => format!("job {id}"),
            Resource::Events => "/v1/events".into(),
        };
        return unauthorized(
            format!("the share token is for {what} only, not {path}"),
            Some("invalid_token"),
        );
    }
    if req.method() != Method::GET && req.method() != Method::HEAD {
        return ApiError::Forbidden {
            message: format!(
                "a share token is read-only: {} needs the access token",
                req.method()
            ),
            challenge: "Bearer realm=\"radiant\", error=\"insufficient_scope\"".into(),
        }
        .into_response();
    }
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_opens_its_resource_until_it_expires() {
        let a = Auth::new(Some("0123456789abcdef-secret")).unwrap();
        let id = Uuid::new_v4();
        let t = a.sign(Resource::Job(id), 1000);
        assert_eq!(a.verify(&t, 999), Ok(Resource::Job(id)));
        assert_eq!(a.verify(&t, 1000), Err(Refusal::Expired));
        // Another key (another access token) does not accept it.
        let b = Auth::new(Some("0123456789abcdef-other")).unwrap();
        assert_eq!(b.verify(&t, 999), Err(Refusal::BadSignature));
        // Every field is signed.
        let other = Uuid::new_v4();
        let forged = t.replace(&id.to_string(), &other.to_string());
        assert_eq!(a.verify(&forged, 999), Err(Refusal::BadSignature));
        let later = t.replace(".1000.", ".2000.");
        assert_eq!(a.verify(&later, 999), Err(Refusal::BadSignature));
        let events = t.replace(&id.to_string(), "events");
        assert_eq!(a.verify(&events, 999), Err(Refusal::BadSignature));
        for bad in [
            "",
            "v1",
            "v2.events.read.5.00",
            "v1.events.write.5.00",
            "v1.x.read.5.00",
            "v1.events.read.x.00",
            "v1.events.read.5.zz",
            "v1.events.read.5.0",
            "v1.events.read.5.00.00",
        ] {
            assert_eq!(a.verify(bad, 0), Err(Refusal::Malformed), "{bad}");
        }
    }

    #[test]
    fn resources_cover_their_own_paths_only() {
        let id = Uuid::new_v4();
        let r = Resource::Job(id);
        assert!(r.covers(&format!("/v1/jobs/{id}")));
        assert!(r.covers(&format!("/v1/jobs/{id}/frames")));
        assert!(!r.covers(&format!("/v1/jobs/{id}x/frames")));
        assert!(!r.covers(&format!("/v1/jobs/{}", Uuid::new_v4())));
        assert!(!r.covers("/v1/jobs"));
        assert!(!r.covers("/v1/events"));
        assert!(Resource::Events.covers("/v1/events"));
        assert!(!Resource::Events.covers("/v1/events/share"));
    }

    #[test]
    fn the_token_parameter_is_taken_out_of_the_query() {
        let (t, u) = take_token(&"/a?format=exr&token=abc&x=1".parse().unwrap());
        assert_eq!(t.as_deref(), Some("abc"));
        assert_eq!(u.unwrap().to_string(), "/a?format=exr&x=1");
        let (t, u) = take_token(&"/a?token=abc&token=def".parse().unwrap());
        assert_eq!(t.as_deref(), Some("abc"));
        assert_eq!(u.unwrap().to_string(), "/a");
        let (t, u) = take_token(&"/a?format=exr".parse().unwrap());
        assert_eq!((t, u), (None, None));
    }

    #[test]
    fn bearer_tokens_compare_whole() {
        let a = Auth::new(Some("0123456789abcdef-secret")).unwrap();
        assert!(a.bearer_ok("0123456789abcdef-secret"));
        assert!(!a.bearer_ok("0123456789abcdef-secre"));
        assert!(!a.bearer_ok("0123456789abcdef-secret2"));
        assert!(!a.bearer_ok(""));
    }
}
