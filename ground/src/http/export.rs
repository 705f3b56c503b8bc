//! `GET /api/export?format=coco|voc|yolo`: the current flight's labels with
//! every trained frame, as a zip (the files `clickbait-ground export` writes).

use super::error::ApiError;
use super::AppState;
use crate::export::{self, Format};
use axum::extract::{Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::sync::Arc;

/// `?format=`.
#[derive(Deserialize)]
pub struct Params {
    format: Option<String>,
}

/// The zip, built off the async workers (it reads every frame).
pub async fn zip(
    State(app): State<Arc<AppState>>,
    Query(params): Query<Params>,
) -> Result<Response, ApiError> {
    let Some(log) = app.flight.clone() else {
        return Err(ApiError::precondition(
            "this station keeps no journal (serve --journal FILE)",
        ));
    };
    let name = params.format.unwrap_or_default();
    let format: Format = name
        .parse()
        .map_err(|e: export::ExportError| ApiError::invalid(e.to_string()))?;
    let flight = log.flight();
    let zipped = tokio::task::spawn_blocking(move || export::to_zip(log.journal(), flight, format))
        .await
        .map_err(|e| ApiError::journal(format!("the export stopped: {e}")))?
        .map_err(|e| ApiError::journal(format!("the export: {e}")))?;
    let file = format!(
        "attachment; filename=\"clickbait-flight-{flight}-{}.zip\"",
        format.as_str()
    );
    Ok((
        [
            (header::CONTENT_TYPE, "application/zip".to_string()),
            (header::CONTENT_DISPOSITION, file),
        ],
        zipped.0,
    )
        .into_response())
}
