//! Every error the API returns: a status and a JSON object with a stable
//! `code` and a `message` for people (and, for layouts, where each problem is).

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

/// A problem in an uploaded layout, at a 1-based line and column (0 for a
/// problem with a field's value, which `field` names instead).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, ToSchema)]
pub struct LayoutProblem {
    pub line: usize,
    pub col: usize,
    /// The JSON field a value problem is in, e.g. `blocks[1].max[2]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    pub message: String,
}

/// The body of every error response.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ErrorBody {
    /// Stable, machine-readable: `not_found`, `bad_request`, `invalid_layout`,
    /// `payload_too_large`, `busy`, `timeout`, `internal`, ...
    pub code: String,
    pub message: String,
    /// For `invalid_layout`: every problem found in the text.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<LayoutProblem>,
}

#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub body: ErrorBody,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> Self {
        Self {
            status,
            body: ErrorBody {
                code: code.into(),
                message: message.into(),
                problems: vec![],
            },
        }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    /// A well-formed request asking for something invalid (a bad field value).
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", message)
    }

    pub fn layout(problems: Vec<LayoutProblem>) -> Self {
        let first = problems
            .first()
            .map(|p| match &p.field {
                Some(f) => format!("{f}: {}", p.message),
                None => format!("{}:{}: {}", p.line, p.col, p.message),
            })
            .unwrap_or_default();
        let mut e = Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_layout",
            format!(
                "the layout has {} problem(s); first: {first}",
                problems.len()
            ),
        );
        e.body.problems = problems;
        e
    }

    pub fn busy() -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            "every worker is busy; retry shortly",
        )
    }

    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }
}

impl IntoResponse for ApiError {
    /// The body also rides in the response's extensions, for the error log.
    fn into_response(self) -> Response {
        let mut res = (self.status, Json(self.body.clone())).into_response();
        res.extensions_mut().insert(self.body);
        res
    }
}
