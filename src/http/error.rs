//! One error type for every answer that is not a success: RFC 9457 problem+json.
//!
//! `{"type", "title", "status", "detail", "errors": [{"field", "message"}], "request_id"}`.
//! Internal details (panic messages) are logged, never sent.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::kernels::KernelError;

/// The media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// One field-level complaint.
#[derive(Debug, Clone, Serialize, ToSchema, PartialEq)]
pub struct FieldError {
    /// JSON path of the offending field (`sigma`, `image.data`, `kernel[2]`), or `body`.
    pub field: String,
    /// What is wrong, with the allowed range and the value received where there is one.
    pub message: String,
}

/// An RFC 9457 problem document.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Problem {
    /// A URI naming the problem kind (`about:blank` style, stable per status).
    #[serde(rename = "type")]
    pub kind: String,
    /// Short human-readable summary of the kind.
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    /// What happened for this request.
    pub detail: String,
    /// Field-level errors (empty when the problem is not about fields).
    pub errors: Vec<FieldError>,
    /// The request id (also in the `x-request-id` header), to quote when reporting a 500.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
}

/// An error answer: status, detail, field errors, and optionally a `Retry-After`.
#[derive(Debug, Clone)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Human-readable detail.
    pub detail: String,
    /// Field-level errors.
    pub errors: Vec<FieldError>,
    /// Seconds for `Retry-After` (503).
    pub retry_after: Option<u32>,
    /// Request id, filled in by the handler that knows it.
    pub request_id: Option<String>,
    /// Add `WWW-Authenticate: Bearer` (401).
    pub www_authenticate: bool,
}

impl ApiError {
    /// An error with a status and a detail.
    pub fn new(status: StatusCode, detail: impl Into<String>) -> Self {
        Self {
            status,
            detail: detail.into(),
            errors: Vec::new(),
            retry_after: None,
            request_id: None,
            www_authenticate: false,
        }
    }
    /// 400: the request cannot be parsed (malformed JSON, bad base64, undecodable image).
    pub fn bad_request(field: &str, message: impl Into<String>) -> Self {
        Self::field(StatusCode::BAD_REQUEST, field, message)
    }
    /// 422: well-formed but invalid.
    pub fn invalid(field: &str, message: impl Into<String>) -> Self {
        Self::field(StatusCode::UNPROCESSABLE_ENTITY, field, message)
    }
    /// 413: too large.
    pub fn too_large(field: &str, message: impl Into<String>) -> Self {
        Self::field(StatusCode::PAYLOAD_TOO_LARGE, field, message)
    }
    /// An error about one field.
    pub fn field(status: StatusCode, field: &str, message: impl Into<String>) -> Self {
        let message = message.into();
        Self {
            status,
            detail: format!("{field}: {message}"),
            errors: vec![FieldError {
                field: field.to_string(),
                message,
            }],
            retry_after: None,
            request_id: None,
            www_authenticate: false,
        }
    }
    /// 422 when `value` is outside `[lo, hi]` (NaN included).
    pub fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
        field: &str,
        value: T,
        lo: T,
        hi: T,
    ) -> Result<(), ApiError> {
        if !(lo <= value && value <= hi) {
            return Err(Self::invalid(
                field,
                format!("must be in [{lo}, {hi}], got {value}"),
            ));
        }
        Ok(())
    }
    /// Attaches the request id.
    pub fn with_request_id(mut self, id: &str) -> Self {
        self.request_id = Some(id.to_string());
        self
    }

    /// The problem document of this error.
    pub fn problem(&self) -> Problem {
        Problem {
            kind: format!("https://fovea.dev/problems/{}", self.status.as_u16()),
            title: self
                .status
                .canonical_reason()
                .unwrap_or("Error")
                .to_string(),
            status: self.status.as_u16(),
            detail: self.detail.clone(),
            errors: self.errors.clone(),
            request_id: self.request_id.clone(),
        }
    }
}

impl From<KernelError> for ApiError {
    fn from(e: KernelError) -> Self {
        match e {
            KernelError::Invalid { field, message } => ApiError::invalid(&field, message),
            KernelError::Cancelled => ApiError::new(
                StatusCode::GATEWAY_TIMEOUT,
                "the job ran past its deadline and was cancelled",
            ),
            KernelError::Failed(msg) => ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, msg),
        }
    }
}

impl From<serde_path_to_error::Error<serde_json::Error>> for ApiError {
    fn from(e: serde_path_to_error::Error<serde_json::Error>) -> Self {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let msg = inner.to_string();
        // serde reports a missing field at its parent's path with the name in the message.
        // An unknown field too, when it is reported at its object's path.
        let missing = msg
            .strip_prefix("missing field `")
            .or_else(|| msg.strip_prefix("unknown field `"))
            .and_then(|r| r.split('`').next())
            .filter(|name| !path.ends_with(name));
        let field = match (path.as_str(), missing) {
            ("" | ".", Some(name)) => name.to_string(),
            (p, Some(name)) => format!("{p}.{name}"),
            ("" | ".", None) => "body".to_string(),
            (p, None) => p.to_string(),
        };
        match inner.classify() {
            serde_json::error::Category::Data => ApiError::invalid(&field, inner.to_string()),
            _ => ApiError::bad_request("body", format!("malformed JSON: {inner}")),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self.problem()).unwrap_or_default();
        let mut resp = (self.status, body).into_response();
        let h = resp.headers_mut();
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if let Some(s) = self.retry_after {
            h.insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if self.www_authenticate {
            h.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        resp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_check_names_field_range_and_value() {
        let e = ApiError::check_range("sigma", 0.0f32, 0.01, 100.0).unwrap_err();
        assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(e.errors[0].field, "sigma");
        assert!(e.errors[0].message.contains("[0.01, 100]") && e.errors[0].message.contains('0'));
        assert!(ApiError::check_range("x", f32::NAN, 0.0, 1.0).is_err());
    }

    #[test]
    fn serde_errors_are_classified() {
        #[derive(serde::Deserialize, Debug)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct T {
            a: u32,
        }
        let bad: Result<T, _> = serde_path_to_error::deserialize(
            &mut serde_json::Deserializer::from_str("{\"a\": -1}"),
        );
        let e = ApiError::from(bad.unwrap_err());
        assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(e.errors[0].field, "a");
        let syntax: Result<T, _> =
            serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_str("{\"a\": "));
        assert_eq!(
            ApiError::from(syntax.unwrap_err()).status,
            StatusCode::BAD_REQUEST
        );
        let unknown: Result<T, _> = serde_path_to_error::deserialize(
            &mut serde_json::Deserializer::from_str("{\"a\": 1, \"b\": 2}"),
        );
        let e = ApiError::from(unknown.unwrap_err());
        assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(e.detail.contains('b'));
    }
}
