//! Every error the API returns: a status and a JSON object with a stable
//! `code` and a `message` for people (and, for layouts, where each problem is).

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use sap_envs::Invalid;
use sap_models::error::Error;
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
    /// Stable, machine-readable: `not_found`, `bad_request`, `invalid_layout`, `fixed_level`,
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

/// Longest message an answer (and its log line) carries: a message echoing
/// a client's 200 KB name keeps only its start.
pub const MAX_MESSAGE_BYTES: usize = 1024;

/// `message` cut to [`MAX_MESSAGE_BYTES`] at a character boundary, saying how long it was.
fn bounded(mut message: String) -> String {
    if message.len() > MAX_MESSAGE_BYTES {
        let total = message.len();
        let mut cut = MAX_MESSAGE_BYTES;
        while !message.is_char_boundary(cut) {
            cut -= 1;
        }
        message.truncate(cut);
        message.push_str(&format!("... ({total} bytes in all)"));
    }
    message
}

impl ApiError {
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> Self {
        Self {
            status,
            body: ErrorBody {
                code: code.into(),
                message: bounded(message.into()),
                problems: vec![],
            },
        }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    /// A well-formed request asking for something invalid (a bad field value).
    pub fn invalid(message: impl std::fmt::Display) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
            message.to_string(),
        )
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

    /// A shipped level (or one of the real game's stages) asked to be deleted.
    pub fn fixed_level(id: &str) -> Self {
        Self::new(
            StatusCode::FORBIDDEN,
            "fixed_level",
            format!("`{id}` is not an upload; only uploads can be deleted"),
        )
    }

    pub fn busy() -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            "every worker is busy; retry shortly",
        )
    }

    pub fn internal(message: impl std::fmt::Display) -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            message.to_string(),
        )
    }
}

/// A library error as the API's answer, by whose fault it is: the user's
/// input is 422, a network this server has not loaded 404, a deadline 503
/// `timeout`, a failure of ours 500.
impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        let message = e.to_string();
        match e {
            Error::Config { .. }
            | Error::Invalid(_)
            | Error::Method { .. }
            | Error::UnknownNetwork { .. }
            | Error::Unsupported(_)
            | Error::Data(_)
            | Error::Env(_) => ApiError::invalid(message),
            Error::MissingNetwork(_) => ApiError::not_found(message),
            Error::Stopped => ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "timeout", message),
            Error::Internal(_)
            | Error::Nes(_)
            | Error::Collect(_)
            | Error::Tensor(_)
            | Error::Checkpoint(_)
            | Error::Weights(_)
            | Error::Io { .. } => ApiError::internal(message),
        }
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.body.message, self.body.code)
    }
}

impl std::error::Error for ApiError {}

impl From<Invalid> for ApiError {
    fn from(e: Invalid) -> Self {
        ApiError::invalid(e.0)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_errors_map_to_whose_problem_they_are() {
        let cases = [
            (Error::config("plan", "horizon = 0"), 422, "invalid_request"),
            (
                Error::Invalid(Invalid("no exit".into())),
                422,
                "invalid_request",
            ),
            (
                Error::Method {
                    name: "nope".into(),
                    known: "sap".into(),
                },
                422,
                "invalid_request",
            ),
            (
                Error::UnknownNetwork {
                    name: "nope".into(),
                    known: "sap".into(),
                },
                422,
                "invalid_request",
            ),
            (
                Error::unsupported("no `rudder-perfect`"),
                422,
                "invalid_request",
            ),
            (
                Error::data("a dataset of another world"),
                422,
                "invalid_request",
            ),
            (Error::MissingNetwork("bc".into()), 404, "not_found"),
            (Error::Stopped, 503, "timeout"),
            (Error::Tensor("dtype".into()), 500, "internal"),
            (
                Error::internal("a config that would not encode"),
                500,
                "internal",
            ),
        ];
        for (e, status, code) in cases {
            let message = e.to_string();
            let api = ApiError::from(e);
            assert_eq!(
                (api.status.as_u16(), api.body.code.as_str()),
                (status, code)
            );
            assert_eq!(api.body.message, message);
        }
        assert_eq!(
            Error::config("plan", "horizon = 0").to_string(),
            "[plan] horizon = 0"
        );
    }

    #[test]
    fn a_long_echo_is_cut_at_a_character_boundary() {
        let name = "é".repeat(100_000);
        let e = ApiError::not_found(format!("no level `{name}`"));
        let m = &e.body.message;
        assert!(m.len() < MAX_MESSAGE_BYTES + 40, "{} bytes", m.len());
        assert!(
            m.starts_with("no level `éé") && m.ends_with("(200011 bytes in all)"),
            "{m}"
        );
        assert_eq!(ApiError::invalid("short").body.message, "short");
    }
}
