//! Request extractors whose every rejection is an [`ApiError`] (JSON, not
//! axum's plain text).

use super::error::ApiError;
use axum::Json;
use axum::extract::{FromRequest, FromRequestParts, Path, Request};
use axum::http::StatusCode;
use serde::de::DeserializeOwned;

/// JSON bodies whose every rejection (bad JSON, too large, wrong type) is an [`ApiError`].
#[derive(Debug)]
pub struct ApiJson<T>(pub T);

fn rejection(status: StatusCode, text: String) -> ApiError {
    let code = match status {
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid_request",
        _ => "bad_request",
    };
    ApiError::new(status, code, text)
}

/// A body is read as JSON first, then typed: a number with no fraction
/// (`7.0`, which JSON Schema counts as an integer) is read as that integer.
impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        let Json(mut v) = Json::<serde_json::Value>::from_request(req, state)
            .await
            .map_err(|r| rejection(r.status(), r.body_text()))?;
        whole_numbers(&mut v);
        serde_path_to_error::deserialize(v)
            .map(ApiJson)
            .map_err(|e| rejection(StatusCode::UNPROCESSABLE_ENTITY, field_message(&e)))
    }
}

/// A typing error as a person reads it: the field first, and "a whole
/// number >= 0" for serde's unsigned-integer types.
fn field_message(e: &serde_path_to_error::Error<serde_json::Error>) -> String {
    let mut text = e.inner().to_string();
    for t in ["u64", "u32", "u16", "u8", "usize"] {
        text = text.replace(&format!("expected {t}"), "expected a whole number >= 0");
    }
    match e.path().to_string().as_str() {
        "." => text,
        path => format!("`{path}`: {text}"),
    }
}

/// Every float in `v` that is a whole number in `i64`'s range, as an integer.
fn whole_numbers(v: &mut serde_json::Value) {
    use serde_json::Value;
    match v {
        Value::Number(n) if !n.is_i64() && !n.is_u64() => {
            if let Some(f) = n.as_f64()
                && f.fract() == 0.0
                && f.abs() < 9.0e15
            {
                *v = Value::from(f as i64);
            }
        }
        Value::Array(items) => items.iter_mut().for_each(whole_numbers),
        Value::Object(fields) => fields.values_mut().for_each(whole_numbers),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_floats_read_as_integers_and_fractions_stay() {
        let mut v = serde_json::json!({"seed": 7.0, "a": [1.5, -2.0, 3], "b": {"c": 1e300}});
        whole_numbers(&mut v);
        assert_eq!(
            v,
            serde_json::json!({"seed": 7, "a": [1.5, -2, 3], "b": {"c": 1e300}})
        );
        let seed: u64 = serde_json::from_value(v["seed"].clone()).expect("an integer");
        assert_eq!(seed, 7);
    }
}

/// Path segments, likewise (a segment that is not UTF-8 once decoded, say).
#[derive(Debug)]
pub struct ApiPath<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> FromRequestParts<S> for ApiPath<T> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, ApiError> {
        Path::<T>::from_request_parts(parts, state)
            .await
            .map(|Path(v)| ApiPath(v))
            .map_err(|r| rejection(StatusCode::BAD_REQUEST, r.body_text()))
    }
}

/// Query strings, likewise.
#[derive(Debug)]
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, ApiError> {
        axum::extract::Query::<T>::from_request_parts(parts, state)
            .await
            .map(|axum::extract::Query(v)| ApiQuery(v))
            .map_err(|r| rejection(StatusCode::BAD_REQUEST, r.body_text()))
    }
}
