//! `GET /api/events`: the station's [`Event`]s on a WebSocket, as JSON text.

use super::AppState;
use crate::events::Event;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use std::sync::Arc;
use tokio::sync::broadcast::error::RecvError;

/// Upgrades to the events socket.
pub async fn socket(ws: WebSocketUpgrade, State(app): State<Arc<AppState>>) -> Response {
    ws.on_upgrade(move |socket| relay(socket, app))
}

/// Sends every event until the page leaves or the station shuts down. A
/// page that falls behind skips the oldest events; what it sends is ignored
/// (commands are POSTs).
async fn relay(mut socket: WebSocket, app: Arc<AppState>) {
    let mut events = app.fleet.subscribe();
    let mut shutdown = app.shutdown.clone();
    let first = Event::Fleet {
        edges: app.fleet.views(),
    };
    if send(&mut socket, &first).await.is_err() {
        return;
    }
    loop {
        tokio::select! {
            event = events.recv() => match event {
                Ok(event) => {
                    if send(&mut socket, &event).await.is_err() {
                        return;
                    }
                }
                Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => break,
            },
            message = socket.recv() => match message {
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => return,
                Some(Ok(_)) => continue,
            },
            _ = shutdown.wait() => break,
        }
    }
    let _ = socket.send(Message::Close(None)).await;
}

async fn send(socket: &mut WebSocket, event: &Event) -> Result<(), axum::Error> {
    let text = serde_json::to_string(event).expect("events serialise");
    socket.send(Message::Text(text.into())).await
}
