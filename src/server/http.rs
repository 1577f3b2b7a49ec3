//! What every resource's handlers share: our extractors ([`JobId`],
//! [`PathText`], [`JsonBody`], [`MaybeJson`], [`ApiQuery`]) with one mapping
//! of axum's rejections to [`ApiError`], so every refusal is the contract's
//! JSON; and small response helpers.

use super::error::ApiError;
use super::AppState;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::request::Parts;
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use serde::de::{DeserializeOwned, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;
use uuid::Uuid;

impl From<PathRejection> for ApiError {
    fn from(e: PathRejection) -> Self {
        ApiError::BadRequest {
            code: "invalid_path",
            message: format!("the path cannot be read: {}", e.body_text()),
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(e: QueryRejection) -> Self {
        ApiError::BadRequest {
            code: "invalid_query",
            message: e.body_text(),
        }
    }
}

/// The error for a body that could not be read (too large, cut off, too
/// slow).
pub fn body_error(limit: usize, e: BytesRejection) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        return ApiError::PayloadTooLarge {
            message: format!("the body is over this server's limit of {limit} bytes"),
        };
    }
    let text = e.body_text();
    if text.contains("timed out") || text.contains("timeout") {
        return ApiError::Timeout {
            message: "the body was not sent in time".into(),
        };
    }
    ApiError::BadRequest {
        code: "invalid_body",
        message: text,
    }
}

/// A job id from the path (`/v1/jobs/{id}…`): a malformed one names no job
/// (404 `job_not_found`); a path that cannot be decoded is a 400.
#[derive(Clone, Copy, Debug)]
pub struct JobId(pub Uuid);

impl<S: Send + Sync> FromRequestParts<S> for JobId {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let Path(raw) = Path::<String>::from_request_parts(parts, state).await?;
        raw.parse()
            .map(JobId)
            .map_err(|_| ApiError::job_not_found(&raw))
    }
}

/// An id of another resource from the path, as text (its handler says
/// what a bad one means).
pub struct PathText(pub String);

impl<S: Send + Sync> FromRequestParts<S> for PathText {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let Path(raw) = Path::<String>::from_request_parts(parts, state).await?;
        Ok(PathText(raw))
    }
}

/// A query string of `T` (which refuses unknown keys): 400 `invalid_query`.
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let Query(q) = Query::<T>::from_request_parts(parts, state).await?;
        Ok(ApiQuery(q))
    }
}

/// 415 unless the body is declared JSON (`application/json` or `…+json`).
/// A body without a `Content-Type` is refused too: a web page can send one
/// without a CORS preflight, and a JSON API must not take it.
pub fn require_json(headers: &HeaderMap) -> Result<(), ApiError> {
    let Some(ct) = headers.get(header::CONTENT_TYPE) else {
        return Err(ApiError::UnsupportedMediaType {
            message: "the body needs \"Content-Type: application/json\"".into(),
        });
    };
    let ct = ct.to_str().unwrap_or("");
    let mime = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    if mime != "application/json" && !mime.ends_with("+json") {
        return Err(ApiError::UnsupportedMediaType {
            message: format!("the body must be application/json, not {ct:?}"),
        });
    }
    Ok(())
}

/// A JSON body: declared JSON (415 otherwise), within the body limit
/// (413), sent in time (408), not empty (400). It stays bytes until the
/// handler parses it with [`parse_json`] (on a
/// blocking thread when it may be large, borrowing from it where it can).
pub struct JsonBody(pub Bytes);

impl FromRequest<AppState> for JsonBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, ApiError> {
        require_json(req.headers())?;
        let body = read_body(req, state).await?;
        if body.iter().all(u8::is_ascii_whitespace) {
            return Err(ApiError::BadRequest {
                code: "invalid_body",
                message: "the body is empty: expected a JSON object".into(),
            });
        }
        Ok(JsonBody(body))
    }
}

async fn read_body(req: Request, state: &AppState) -> Result<Bytes, ApiError> {
    let limit = state.config.limits.max_body_bytes;
    Bytes::from_request(req, state)
        .await
        .map_err(|e| body_error(limit, e))
}

/// An optional JSON body read as `T`: an empty body is `None` (and needs
/// no `Content-Type`); any other has [`JsonBody`]'s checks and is parsed.
pub struct MaybeJson<T>(pub Option<T>);

impl<T: DeserializeOwned> FromRequest<AppState> for MaybeJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, ApiError> {
        let headers = req.headers().clone();
        let body = read_body(req, state).await?;
        if body.iter().all(u8::is_ascii_whitespace) {
            return Ok(MaybeJson(None));
        }
        require_json(&headers)?;
        parse_json(&body).map(|v| MaybeJson(Some(v)))
    }
}

/// Reads a JSON object as `T` (every body of this API is an object): 400
/// `malformed_json` for bad JSON, 422 `invalid_request` (with the pointer)
/// for another value than an object, a duplicate key anywhere or a value
/// of the wrong shape.
pub fn parse_json<'a, T: Deserialize<'a>>(body: &'a [u8]) -> Result<T, ApiError> {
    check_json(body)?;
    if body.trim_ascii_start().first() != Some(&b'{') {
        return Err(ApiError::unprocessable(
            "invalid_request",
            "",
            "expected a JSON object",
        ));
    }
    let de = &mut serde_json::Deserializer::from_slice(body);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let pointer = crate::scene::pointer_of(e.path());
        ApiError::unprocessable("invalid_request", pointer, e.into_inner().to_string())
    })
}

/// Checks that `body` is one JSON document with no key twice in any
/// object (JSON parsers disagree on which of two keys wins, so neither is
/// taken). Walks the text once without building it.
pub fn check_json(body: &[u8]) -> Result<(), ApiError> {
    let mut de = serde_json::Deserializer::from_slice(body);
    let mut dup = None;
    let r = Walk {
        path: String::new(),
        dup: &mut dup,
    }
    .deserialize(&mut de)
    .and_then(|()| de.end());
    match (r, dup) {
        (_, Some((path, key))) => Err(ApiError::unprocessable(
            "invalid_request",
            path,
            format!("the key {key:?} appears twice in this object"),
        )),
        (Err(e), None) => Err(ApiError::BadRequest {
            code: "malformed_json",
            message: format!("the body is not valid JSON: {e}"),
        }),
        (Ok(()), None) => Ok(()),
    }
}

/// A visitor that walks any JSON value, noting the first duplicate key.
struct Walk<'a> {
    path: String,
    dup: &'a mut Option<(String, String)>,
}

impl<'de> DeserializeSeed<'de> for Walk<'_> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Walk<'_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let mut i = 0usize;
        loop {
            let path = format!("{}/{i}", self.path);
            let seed = Walk {
                path,
                dup: &mut *self.dup,
            };
            if seq.next_element_seed(seed)?.is_none() {
                return Ok(());
            }
            i += 1;
        }
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            let escaped = key.replace('~', "~0").replace('/', "~1");
            let path = format!("{}/{escaped}", self.path);
            if !seen.insert(key.clone()) {
                *self.dup = Some((path, key));
                return Err(serde::de::Error::custom("duplicate key"));
            }
            map.next_value_seed(Walk {
                path,
                dup: &mut *self.dup,
            })?;
        }
        Ok(())
    }
}

/// 201 with a `Location`.
pub fn created(location: &str, body: impl IntoResponse) -> Response {
    let mut resp = (StatusCode::CREATED, body).into_response();
    if let Ok(loc) = HeaderValue::from_str(location) {
        resp.headers_mut().insert(header::LOCATION, loc);
    }
    resp
}

/// An SVG response that is never cached (it changes while a job runs).
pub fn svg_response(svg: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        svg,
    )
        .into_response()
}

/// An image format the API serves.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Format {
    Png,
    Exr,
}

impl Format {
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Png => "image/png",
            Format::Exr => "image/x-exr",
        }
    }
    pub fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Exr => "exr",
        }
    }
}

/// The fallback for unknown routes.
pub async fn not_found(uri: Uri) -> ApiError {
    ApiError::NotFound {
        code: "not_found",
        message: format!("no route {}", uri.path()),
    }
}

/// The fallback for a known route with another method.
pub async fn method_not_allowed(method: Method, uri: Uri) -> ApiError {
    ApiError::MethodNotAllowed {
        message: format!("{method} is not allowed on {}", uri.path()),
    }
}

/// Deserializes an integer that JSON Schema would call one: `246` and
/// `246.0` alike (both are the integer 246 there), but not `246.5`.
pub fn integer_u64<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<u64>, D::Error> {
    let v: Option<serde_json::Number> = Option::deserialize(d)?;
    let Some(n) = v else { return Ok(None) };
    if let Some(u) = n.as_u64() {
        return Ok(Some(u));
    }
    match n.as_f64() {
        Some(f) if f.fract() == 0.0 && (0.0..=u64::MAX as f64).contains(&f) => Ok(Some(f as u64)),
        _ => Err(serde::de::Error::custom(format!(
            "expected a whole number of seconds, got {n}"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicate_keys_are_found_anywhere_with_their_pointer() {
        assert!(check_json(br#"{"a": [1, {"b": 2, "c": {"d": null}}]}"#).is_ok());
        match check_json(br#"{"a": [1, {"b": 2, "b": 3}]}"#) {
            Err(ApiError::Unprocessable { path, .. }) => {
                assert_eq!(path.as_deref(), Some("/a/1/b"))
            }
            other => panic!("{other:?}"),
        }
        match check_json(br#"{"a/b": 1, "a/b": 2}"#) {
            Err(ApiError::Unprocessable { path, .. }) => assert_eq!(path.as_deref(), Some("/a~1b")),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            check_json(br#"{"a": 1} x"#),
            Err(ApiError::BadRequest {
                code: "malformed_json",
                ..
            })
        ));
        assert!(matches!(
            check_json(br#"{"a": "#),
            Err(ApiError::BadRequest {
                code: "malformed_json",
                ..
            })
        ));
    }
}
