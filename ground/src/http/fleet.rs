//! The fleet's routes: list, add and remove edges.

use super::error::ApiError;
use super::json::Json;
use super::AppState;
use crate::fleet::EdgeView;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// `{"edges": [EdgeView, ...]}`.
#[derive(Serialize, Deserialize)]
pub struct FleetReply {
    /// Every edge, in the order added.
    pub edges: Vec<EdgeView>,
}

/// `GET /api/fleet`.
pub async fn list(State(app): State<Arc<AppState>>) -> axum::Json<FleetReply> {
    axum::Json(FleetReply {
        edges: app.fleet.views(),
    })
}

/// `{"url": "http://host:port", "token": "optional"}`.
#[derive(Deserialize)]
pub struct AddEdge {
    url: String,
    token: Option<String>,
}

/// `POST /api/edges`: 201 and the new edge, its link `connecting`.
pub async fn add(
    State(app): State<Arc<AppState>>,
    Json(edge): Json<AddEdge>,
) -> Result<(StatusCode, axum::Json<EdgeView>), ApiError> {
    let view = app.fleet.add(&edge.url, edge.token.as_deref())?;
    Ok((StatusCode::CREATED, axum::Json(view)))
}

/// `DELETE /api/edges/{id}`: 204.
pub async fn remove(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    app.fleet.remove(&id)?;
    Ok(StatusCode::NO_CONTENT)
}
