//! One error type for every handler: a status, a stable code, a message and,
//! for bad values, the JSON pointer of the value. Server faults are logged
//! with their cause and answered with a generic message.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

#[derive(Debug)]
pub enum ApiError {
    /// 400: the request cannot be read (malformed JSON, bad query).
    BadRequest { code: &'static str, message: String },
    /// 401: no token, or a wrong or expired one; `challenge` is the
    /// `WWW-Authenticate` header.
    Unauthorized { message: String, challenge: String },
    /// 403: a valid share token used for more than reading.
    Forbidden { message: String, challenge: String },
    /// 403: a request this server refuses whatever the token: a `Host`
    /// that is not this loopback server's, or a state change from a web
    /// page of another origin.
    Refused { code: &'static str, message: String },
    /// 404: no such route, job or image.
    NotFound { code: &'static str, message: String },
    /// 405: the route exists, the method does not.
    MethodNotAllowed { message: String },
    /// 408: the client did not send its body in time.
    Timeout { message: String },
    /// 409: the job is not in a state that allows this.
    Conflict { code: &'static str, message: String },
    /// 413: the body is over the configured limit.
    PayloadTooLarge { message: String },
    /// 415: the body is not JSON.
    UnsupportedMediaType { message: String },
    /// 422: readable but wrong (bad scene or settings, over a limit).
    Unprocessable {
        code: &'static str,
        message: String,
        path: Option<String>,
    },
    /// 429: the queue is full.
    QueueFull { message: String },
    /// 503: the server is shutting down.
    Unavailable { message: String },
    /// 503: the data folder cannot be written (read-only, full, gone); the
    /// cause is logged.
    Storage(anyhow::Error),
    /// 500: our fault; the cause is logged, not sent.
    Internal(anyhow::Error),
}

#[derive(Serialize)]
struct Body<'a> {
    error: Detail<'a>,
}

#[derive(Serialize)]
struct Detail<'a> {
    code: &'a str,
    message: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    path: Option<&'a str>,
}

impl ApiError {
    pub fn unprocessable(
        code: &'static str,
        path: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        ApiError::Unprocessable {
            code,
            message: message.into(),
            path: Some(path.into()),
        }
    }

    pub fn job_not_found(id: &str) -> Self {
        ApiError::NotFound {
            code: "job_not_found",
            message: format!("no job with id {id:?}"),
        }
    }

    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest { .. } => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized { .. } => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden { .. } => StatusCode::FORBIDDEN,
            ApiError::Refused { .. } => StatusCode::FORBIDDEN,
            ApiError::NotFound { .. } => StatusCode::NOT_FOUND,
            ApiError::MethodNotAllowed { .. } => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::Timeout { .. } => StatusCode::REQUEST_TIMEOUT,
            ApiError::Conflict { .. } => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType { .. } => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::Unprocessable { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::QueueFull { .. } => StatusCode::TOO_MANY_REQUESTS,
            ApiError::Unavailable { .. } | ApiError::Storage(_) => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let (code, message, path): (&str, &str, Option<&str>) = match &self {
            ApiError::BadRequest { code, message }
            | ApiError::NotFound { code, message }
            | ApiError::Refused { code, message }
            | ApiError::Conflict { code, message } => (code, message, None),
            ApiError::Unauthorized { message, .. } => ("unauthorized", message, None),
            ApiError::Forbidden { message, .. } => ("forbidden", message, None),
            ApiError::Timeout { message } => ("request_timeout", message, None),
            ApiError::MethodNotAllowed { message } => ("method_not_allowed", message, None),
            ApiError::PayloadTooLarge { message } => ("payload_too_large", message, None),
            ApiError::UnsupportedMediaType { message } => ("unsupported_media_type", message, None),
            ApiError::Unprocessable {
                code,
                message,
                path,
            } => (code, message, path.as_deref()),
            ApiError::QueueFull { message } => ("queue_full", message, None),
            ApiError::Unavailable { message } => ("shutting_down", message, None),
            ApiError::Storage(cause) => {
                tracing::error!(error = format!("{cause:#}"), "storage fault");
                (
                    "storage_unavailable",
                    "the server cannot write its data folder right now; try again later",
                    None,
                )
            }
            ApiError::Internal(cause) => {
                tracing::error!(error = format!("{cause:#}"), "internal error");
                ("internal", "internal server error", None)
            }
        };
        let body = serde_json::to_vec(&Body {
            error: Detail {
                code,
                message,
                path,
            },
        })
        .unwrap_or_else(|_| {
            b"{\"error\":{\"code\":\"internal\",\"message\":\"internal server error\"}}".to_vec()
        });
        let mut resp = (status, body).into_response();
        resp.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        );
        if let ApiError::Unauthorized { challenge, .. } | ApiError::Forbidden { challenge, .. } =
            &self
        {
            if let Ok(v) = HeaderValue::from_str(challenge) {
                resp.headers_mut().insert(header::WWW_AUTHENTICATE, v);
            }
        }
        if matches!(self, ApiError::QueueFull { .. } | ApiError::Storage(_)) {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("5"));
        }
        resp
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        if is_storage_fault_sql(&e) {
            ApiError::Storage(anyhow::Error::new(e).context("store"))
        } else {
            ApiError::Internal(anyhow::Error::new(e).context("store"))
        }
    }
}

impl From<std::io::Error> for ApiError {
    fn from(e: std::io::Error) -> Self {
        if is_storage_fault_io(&e) {
            ApiError::Storage(anyhow::Error::new(e).context("file"))
        } else {
            ApiError::Internal(anyhow::Error::new(e).context("file"))
        }
    }
}

/// Whether an I/O error is the data folder refusing writes (read-only,
/// full, no permission), not a bug.
pub fn is_storage_fault_io(e: &std::io::Error) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        e.kind(),
        K::ReadOnlyFilesystem | K::StorageFull | K::QuotaExceeded | K::PermissionDenied
    )
}

/// The same for the database: SQLite read-only, full, I/O error, cannot
/// open; PostgreSQL not reachable (refused, reset, timed out), out of
/// resources (disk full), shutting down or read-only.
pub fn is_storage_fault_sql(e: &sqlx::Error) -> bool {
    use std::io::ErrorKind as K;
    match e {
        sqlx::Error::Io(io) => {
            is_storage_fault_io(io)
                || matches!(
                    io.kind(),
                    K::ConnectionRefused
                        | K::ConnectionReset
                        | K::ConnectionAborted
                        | K::BrokenPipe
                        | K::UnexpectedEof
                        | K::TimedOut
                        | K::NotConnected
                )
        }
        sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed => true,
        sqlx::Error::Database(d) => {
            if let Some(pg) = d.try_downcast_ref::<sqlx::postgres::PgDatabaseError>() {
                let c = pg.code();
                // 08 connection, 53 insufficient resources, 57P admin
                // shutdown, 25006 read-only transaction.
                return c.starts_with("08")
                    || c.starts_with("53")
                    || c.starts_with("57P")
                    || c == "25006";
            }
            // The primary result code is the low byte of the extended one.
            let code = d.code().and_then(|c| c.parse::<i32>().ok()).unwrap_or(0) & 0xff;
            // SQLITE_PERM 3, READONLY 8, IOERR 10, FULL 13, CANTOPEN 14.
            matches!(code, 3 | 8 | 10 | 13 | 14)
        }
        _ => false,
    }
}

/// Whether any cause in an error chain is a storage fault.
pub fn is_storage_fault(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(is_storage_fault_io)
            || c.downcast_ref::<sqlx::Error>()
                .is_some_and(is_storage_fault_sql)
    })
}

impl From<tokio::task::JoinError> for ApiError {
    fn from(e: tokio::task::JoinError) -> Self {
        ApiError::Internal(anyhow::Error::new(e).context("blocking task"))
    }
}

impl From<anyhow::Error> for ApiError {
    fn from(e: anyhow::Error) -> Self {
        if is_storage_fault(&e) {
            ApiError::Storage(e)
        } else {
            ApiError::Internal(e)
        }
    }
}
