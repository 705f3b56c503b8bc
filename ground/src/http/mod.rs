//! The station's HTTP side (axum): the API of `docs/reference/ground-api.md`
//! and the page's files, over one [`AppState`].
//!
//! - [`fleet`]: list, add and remove edges;
//! - [`commands`]: the operator's commands, relayed to an edge's RPCs;
//! - [`events`]: the `/api/events` WebSocket;
//! - [`export`]: the flight's labels as a zip;
//! - [`web`]: the page's static files;
//! - [`error`] and [`json`]: the API's error body, also for malformed JSON.

pub mod commands;
pub mod error;
pub mod events;
pub mod export;
pub mod fleet;
pub mod json;
pub mod web;

pub use error::ApiError;
pub use web::Web;

use crate::fleet::Fleet;
use crate::flight::FlightLog;
use axum::routing::{any, delete, get, post};
use axum::Router;
use clickbait_edge::serve::Shutdown;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// What every handler shares.
pub struct AppState {
    /// The edges.
    pub fleet: Arc<Fleet>,
    /// Where the page's files come from.
    pub web: Web,
    /// This run's flight in the journal, when the station keeps one.
    pub flight: Option<Arc<FlightLog>>,
    /// Ends the event sockets and the server.
    pub shutdown: Shutdown,
    /// The next click's id.
    next_click: AtomicU64,
}

impl AppState {
    /// The state of a station over `fleet`, journaling into `flight`.
    pub fn new(fleet: Arc<Fleet>, web: Web, flight: Option<Arc<FlightLog>>, shutdown: Shutdown) -> Arc<Self> {
        Arc::new(Self {
            fleet,
            web,
            flight,
            shutdown,
            next_click: AtomicU64::new(1),
        })
    }

    fn next_click_id(&self) -> u64 {
        self.next_click.fetch_add(1, Ordering::Relaxed)
    }
}

/// The station's routes over `state` (for `serve` and the tests).
pub fn app(state: Arc<AppState>) -> Router {
    use commands as c;
    Router::new()
        .route("/api/fleet", get(fleet::list))
        .route("/api/edges", post(fleet::add))
        .route("/api/edges/{id}", delete(fleet::remove))
        .route("/api/edges/{id}/offer", post(c::offer))
        .route("/api/edges/{id}/click", post(c::click))
        .route("/api/edges/{id}/negative", post(c::negative))
        .route("/api/edges/{id}/undo", post(c::undo))
        .route("/api/edges/{id}/stop", post(c::stop))
        .route("/api/edges/{id}/pause", post(c::pause))
        .route("/api/edges/{id}/resume", post(c::resume))
        .route("/api/edges/{id}/reset", post(c::reset))
        .route("/api/edges/{id}/push", post(c::push))
        .route("/api/events", get(events::socket))
        .route("/api/export", get(export::zip))
        .route("/api/{*rest}", any(unknown_route))
        .fallback(web::file)
        .with_state(state)
}

async fn unknown_route(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no API route {}", uri.path()))
}

/// Serves `state` on `listener` until its shutdown, then waits for the
/// requests in flight.
pub async fn serve(listener: tokio::net::TcpListener, state: Arc<AppState>) -> std::io::Result<()> {
    let mut shutdown = state.shutdown.clone();
    axum::serve(listener, app(state))
        .with_graceful_shutdown(async move { shutdown.wait().await })
        .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::{Request, StatusCode};
    use tower::ServiceExt;

    fn state(web: Web) -> Arc<AppState> {
        AppState::new(Fleet::new(), web, None, Shutdown::pair().1)
    }

    async fn send(app: Router, method: &str, uri: &str, body: &str) -> (StatusCode, String, Vec<u8>) {
        let request = Request::builder()
            .method(method)
            .uri(uri)
            .header("content-type", "application/json")
            .body(Body::from(body.to_string()))
            .unwrap();
        let response = app.oneshot(request).await.unwrap();
        let status = response.status();
        let kind = response
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_string())
            .unwrap_or_default();
        let bytes = axum::body::to_bytes(response.into_body(), 1 << 20).await.unwrap();
        (status, kind, bytes.to_vec())
    }

    fn code(body: &[u8]) -> String {
        let json: serde_json::Value = serde_json::from_slice(body).unwrap();
        assert!(json["error"].as_str().is_some_and(|e| !e.is_empty()));
        json["code"].as_str().unwrap().to_string()
    }

    #[tokio::test]
    async fn bad_requests_get_the_apis_error_body() {
        let app = app(state(Web::Embedded));
        let (status, _, body) = send(app.clone(), "GET", "/api/fleet", "").await;
        assert_eq!(
            (status, body.as_slice()),
            (StatusCode::OK, &br#"{"edges":[]}"#[..])
        );
        let cases = [
            ("POST", "/api/edges", "{\"url\": ", 400, "invalid_argument"),
            (
                "POST",
                "/api/edges",
                "{\"token\": \"t\"}",
                400,
                "invalid_argument",
            ),
            (
                "POST",
                "/api/edges",
                "{\"url\": \"ftp://x\"}",
                400,
                "invalid_argument",
            ),
            ("DELETE", "/api/edges/e1", "", 404, "not_found"),
            (
                "POST",
                "/api/edges/e1/click",
                "{\"frame_id\": 1, \"x\": 1, \"y\": 2}",
                404,
                "not_found",
            ),
            ("POST", "/api/edges/e1/click", "[1, 2]", 400, "invalid_argument"),
            ("POST", "/api/edges/e1/stop", "", 404, "not_found"),
            ("GET", "/api/nowhere", "", 404, "not_found"),
            ("GET", "/api/export?format=coco", "", 409, "failed_precondition"),
        ];
        for (method, uri, body, status, word) in cases {
            let (got, kind, answer) = send(app.clone(), method, uri, body).await;
            assert_eq!(got.as_u16(), status, "{method} {uri} {body}");
            assert_eq!(kind, "application/json", "{method} {uri}");
            assert_eq!(code(&answer), word, "{method} {uri} {body}");
        }
    }

    #[tokio::test]
    async fn the_page_is_served_from_a_folder_and_nothing_outside_it() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("index.html"), "<p>page</p>").unwrap();
        std::fs::create_dir(dir.path().join("js")).unwrap();
        std::fs::write(dir.path().join("js/main.js"), "let a;").unwrap();
        std::fs::write(dir.path().join(".secret"), "no").unwrap();
        let app = app(state(Web::Dir(dir.path().to_path_buf())));
        let (status, kind, body) = send(app.clone(), "GET", "/", "").await;
        assert_eq!(
            (status, kind.as_str(), body.as_slice()),
            (StatusCode::OK, "text/html; charset=utf-8", &b"<p>page</p>"[..])
        );
        let (status, kind, _) = send(app.clone(), "GET", "/js/main.js", "").await;
        assert_eq!(
            (status, kind.as_str()),
            (StatusCode::OK, "text/javascript; charset=utf-8")
        );
        for uri in ["/.secret", "/js/../.secret", "/missing.js", "/js//main.js"] {
            assert_eq!(
                send(app.clone(), "GET", uri, "").await.0,
                StatusCode::NOT_FOUND,
                "{uri}"
            );
        }
    }
}
