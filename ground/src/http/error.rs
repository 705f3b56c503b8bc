//! The API's error body, `{"error": "...", "code": "..."}`, and how each
//! failure maps onto a status and a code.

use crate::fleet::FleetError;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use tonic::Code;

/// A failed request: a status, a machine word and words for a person.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    /// The HTTP status.
    pub status: StatusCode,
    /// The machine word (`invalid_argument`, `not_found`, ...).
    pub code: &'static str,
    /// What is wrong, for a person.
    pub message: String,
}

impl ApiError {
    /// 400 `invalid_argument`.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "invalid_argument", message)
    }

    /// 404 `not_found`.
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    /// 409 `failed_precondition`.
    pub fn precondition(message: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "failed_precondition", message)
    }

    /// 503 `unavailable`.
    pub fn unavailable(message: impl Into<String>) -> Self {
        Self::new(StatusCode::SERVICE_UNAVAILABLE, "unavailable", message)
    }

    /// 502 `edge_error`.
    pub fn edge(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_GATEWAY, "edge_error", message)
    }

    /// 500 `journal_error`.
    pub fn journal(message: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "journal_error", message)
    }

    fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({ "error": self.message, "code": self.code });
        (self.status, axum::Json(body)).into_response()
    }
}

/// An edge's answer, by the meaning of its gRPC code.
impl From<tonic::Status> for ApiError {
    fn from(status: tonic::Status) -> Self {
        let message = format!("edge: {}", status.message());
        match status.code() {
            Code::InvalidArgument => Self::invalid(message),
            Code::NotFound => Self::not_found(message),
            Code::FailedPrecondition => Self::precondition(message),
            Code::Unavailable => Self::unavailable(message),
            code => Self::edge(format!("edge: {code}: {}", status.message())),
        }
    }
}

impl From<crate::flight::FlightError> for ApiError {
    fn from(error: crate::flight::FlightError) -> Self {
        Self::journal(format!("the journal: {error}"))
    }
}

impl From<FleetError> for ApiError {
    fn from(error: FleetError) -> Self {
        let message = error.to_string();
        match error {
            FleetError::BadUrl(_) | FleetError::BadToken => Self::invalid(message),
            FleetError::Duplicate { .. } => Self::precondition(message),
            FleetError::Unknown(_) => Self::not_found(message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_codes_map_onto_the_apis_statuses() {
        let cases = [
            (Code::InvalidArgument, 400, "invalid_argument"),
            (Code::NotFound, 404, "not_found"),
            (Code::FailedPrecondition, 409, "failed_precondition"),
            (Code::Unavailable, 503, "unavailable"),
            (Code::ResourceExhausted, 502, "edge_error"),
            (Code::Internal, 502, "edge_error"),
        ];
        for (code, status, word) in cases {
            let e = ApiError::from(tonic::Status::new(code, "why"));
            assert_eq!((e.status.as_u16(), e.code), (status, word), "{code:?}");
            assert!(e.message.contains("why"));
        }
    }
}
