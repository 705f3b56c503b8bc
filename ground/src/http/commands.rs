//! The operator's commands to one edge, each relayed to its RPC: the
//! WebRTC offer, click, negative click, undo, stop, pause, resume, reset,
//! and push (a checkpoint from one edge streamed into another).
//!
//! A click is journaled after the edge answered and before the browser is
//! answered, in one durable write: a click the edge refused leaves no
//! trace, and a crash loses only clicks nobody was told about.

use super::error::ApiError;
use super::json::Json;
use super::AppState;
use crate::events::{ClickEvent, ClickKind, Event};
use crate::fleet::view::state_name;
use crate::fleet::{Acknowledged, BoxJson, EdgeClient, EdgeLink};
use crate::flight;
use axum::extract::{Path, State};
use clickbait_proto::v1 as pb;
use serde::{Deserialize, Serialize};
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::StreamExt;

/// How long an edge may take to answer a command (a push moves a few MiB).
const CALL: Duration = Duration::from_secs(15);
/// Checkpoint chunks buffered between the download and the upload of a push.
const PUSH_BUFFER: usize = 4;

/// Edge `id` and its live client: 404 when unknown, 503 when its link is down.
fn edge(app: &AppState, id: &str) -> Result<(Arc<EdgeLink>, EdgeClient), ApiError> {
    let link = app.fleet.get(id)?;
    let client = link.client().map_err(ApiError::unavailable)?;
    Ok((link, client))
}

/// The edge's answer to a call, within [`CALL`].
async fn call<T>(
    reply: impl Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> Result<T, ApiError> {
    match tokio::time::timeout(CALL, reply).await {
        Ok(reply) => Ok(reply?.into_inner()),
        Err(_) => Err(ApiError::unavailable(format!(
            "the edge did not answer within {CALL:?}"
        ))),
    }
}

/// A field the edge's reply must have.
fn required<T>(field: Option<T>, what: &str) -> Result<T, ApiError> {
    field.ok_or_else(|| ApiError::edge(format!("the edge's reply has no {what}")))
}

/// `{"sdp": ...}` both ways.
#[derive(Deserialize, Serialize)]
pub struct Sdp {
    sdp: String,
}

/// `POST /api/edges/{id}/offer`: the browser's offer for the edge's answer.
pub async fn offer(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
    Json(offer): Json<Sdp>,
) -> Result<axum::Json<Sdp>, ApiError> {
    let (_, mut client) = edge(&app, &id)?;
    let answer = call(client.offer(pb::OfferRequest { sdp: offer.sdp })).await?;
    Ok(axum::Json(Sdp { sdp: answer.sdp }))
}

/// A point on a frame: `{"frame_id", "x", "y"}` in frame pixels.
#[derive(Deserialize)]
pub struct Point {
    frame_id: u64,
    x: f64,
    y: f64,
}

impl Point {
    fn request(&self) -> pb::ClickRequest {
        pb::ClickRequest {
            frame_id: self.frame_id,
            x: self.x,
            y: self.y,
        }
    }
}

/// The answer to a click.
#[derive(Serialize)]
pub struct ClickReply {
    click_id: u64,
    #[serde(rename = "box")]
    bbox: BoxJson,
    state: &'static str,
    round: String,
}

/// `POST /api/edges/{id}/click`: the target is here.
pub async fn click(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
    Json(point): Json<Point>,
) -> Result<axum::Json<ClickReply>, ApiError> {
    let (link, mut client) = edge(&app, &id)?;
    let reply = call(client.click(point.request())).await?;
    let bbox = BoxJson::from(required(reply.bbox, "box")?);
    let state = state_name(reply.state);
    link.update(|v| v.state = state.into());
    let click_id = app
        .acknowledge(&link, &point, ClickKind::Click, bbox, reply.click)
        .await?;
    Ok(axum::Json(ClickReply {
        click_id,
        bbox,
        state,
        round: reply.round,
    }))
}

/// The answer to a negative click.
#[derive(Serialize)]
pub struct NegativeReply {
    click_id: u64,
    region: BoxJson,
}

/// `POST /api/edges/{id}/negative`: this detection is wrong.
pub async fn negative(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
    Json(point): Json<Point>,
) -> Result<axum::Json<NegativeReply>, ApiError> {
    let (link, mut client) = edge(&app, &id)?;
    let reply = call(client.negative_click(point.request())).await?;
    let region = BoxJson::from(required(reply.region, "region")?);
    let click_id = app
        .acknowledge(&link, &point, ClickKind::Negative, region, reply.click)
        .await?;
    Ok(axum::Json(NegativeReply { click_id, region }))
}

/// The answer to an undo.
#[derive(Serialize)]
pub struct UndoReply {
    /// The station's id of the undone click; null when it was not made
    /// through this station.
    undone_click_id: Option<u64>,
    model_version: u64,
    state: &'static str,
}

/// `POST /api/edges/{id}/undo`: take back the newest click (positive or
/// negative) not yet undone.
pub async fn undo(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<axum::Json<UndoReply>, ApiError> {
    let (link, mut client) = edge(&app, &id)?;
    let reply = call(client.undo_click(pb::UndoClickRequest {})).await?;
    let state = state_name(reply.state);
    link.update(|v| {
        v.state = state.into();
        v.model_version = reply.model_version;
    });
    let undone = link.undone(reply.click);
    if let Some(click) = undone {
        if let Some(log) = &app.flight {
            let journaled = crate::journal::ClickId(click.click_id as i64);
            log.undo(journaled, id.clone(), reply.model_version).await?;
        }
        app.fleet.announce(Event::Click(ClickEvent {
            edge: id,
            click_id: click.click_id,
            frame_id: click.frame_id,
            kind: ClickKind::Undo,
            bbox: None,
        }));
    }
    Ok(axum::Json(UndoReply {
        undone_click_id: undone.map(|c| c.click_id),
        model_version: reply.model_version,
        state,
    }))
}

/// `{"state": ...}`.
#[derive(Serialize)]
pub struct EngineReply {
    state: &'static str,
}

/// `POST /api/edges/{id}/stop`: the tracker lost the target.
pub async fn stop(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<axum::Json<EngineReply>, ApiError> {
    let (link, mut client) = edge(&app, &id)?;
    let reply = call(client.stop_tracking(pb::StopTrackingRequest {})).await?;
    let state = state_name(reply.state);
    link.update(|v| v.state = state.into());
    Ok(axum::Json(EngineReply { state }))
}

/// `{"paused": ..., "model_version": ...}`.
#[derive(Serialize)]
pub struct TrainingReply {
    paused: bool,
    model_version: u64,
}

/// A training command on edge `id`: `rpc` on its client, the reply also
/// shown in the fleet.
async fn training<F>(
    app: &AppState,
    id: &str,
    rpc: impl FnOnce(EdgeClient) -> F,
) -> Result<axum::Json<TrainingReply>, ApiError>
where
    F: Future<Output = Result<tonic::Response<pb::TrainingReply>, tonic::Status>>,
{
    let (link, client) = edge(app, id)?;
    let reply = call(rpc(client)).await?;
    link.update(|v| {
        v.training_paused = reply.paused;
        v.model_version = reply.model_version;
    });
    Ok(axum::Json(TrainingReply {
        paused: reply.paused,
        model_version: reply.model_version,
    }))
}

/// `POST /api/edges/{id}/pause`.
pub async fn pause(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<axum::Json<TrainingReply>, ApiError> {
    training(&app, &id, |mut c| async move {
        c.pause_training(pb::PauseTrainingRequest {}).await
    })
    .await
}

/// `POST /api/edges/{id}/resume`.
pub async fn resume(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<axum::Json<TrainingReply>, ApiError> {
    training(&app, &id, |mut c| async move {
        c.resume_training(pb::ResumeTrainingRequest {}).await
    })
    .await
}

/// `POST /api/edges/{id}/reset`: back to the starting weights.
pub async fn reset(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<axum::Json<TrainingReply>, ApiError> {
    let reply = training(
        &app,
        &id,
        |mut c| async move { c.reset(pb::ResetRequest {}).await },
    )
    .await?;
    if let Some(log) = &app.flight {
        log.model_version(id, reply.model_version, "reset").await?;
    }
    Ok(reply)
}

/// `{"to": "e2"}`.
#[derive(Deserialize)]
pub struct PushTo {
    to: String,
}

/// The answer to a push: the receiving edge's new model.
#[derive(Serialize)]
pub struct PushReply {
    model_version: u64,
    rounds: u64,
}

/// `POST /api/edges/{id}/push`: edge `id`'s checkpoint, streamed chunk by
/// chunk from its download into the upload of edge `to`.
pub async fn push(
    State(app): State<Arc<AppState>>,
    Path(id): Path<String>,
    Json(PushTo { to }): Json<PushTo>,
) -> Result<axum::Json<PushReply>, ApiError> {
    if to == id {
        return Err(ApiError::invalid(format!("edge {id} cannot push to itself")));
    }
    let (_, mut from) = edge(&app, &id)?;
    let (target, mut into) = edge(&app, &to)?;
    let mut chunks = call(from.download_checkpoint(pb::DownloadCheckpointRequest {})).await?;
    let (tx, rx) = tokio::sync::mpsc::channel(PUSH_BUFFER);
    // A download that fails ends the upload early: the edge refuses the
    // truncated file, and the download's error is the one reported.
    let download = tokio::spawn(async move {
        while let Some(chunk) = chunks.next().await {
            if tx.send(chunk?).await.is_err() {
                break;
            }
        }
        Ok::<(), tonic::Status>(())
    });
    let uploaded = call(into.upload_checkpoint(tokio_stream::wrappers::ReceiverStream::new(rx))).await;
    match download.await {
        Ok(Ok(())) => {}
        Ok(Err(status)) => return Err(ApiError::from(status)),
        Err(e) => return Err(ApiError::edge(format!("the download stopped: {e}"))),
    }
    let reply = uploaded?;
    target.update(|v| v.model_version = reply.model_version);
    if let Some(log) = &app.flight {
        log.model_version(to, reply.model_version, "push").await?;
    }
    Ok(axum::Json(PushReply {
        model_version: reply.model_version,
        rounds: reply.rounds,
    }))
}

impl AppState {
    /// Records an acknowledged click or negative click (in the journal when
    /// there is one, which gives its id; for undo), and tells the pages.
    async fn acknowledge(
        &self,
        link: &EdgeLink,
        point: &Point,
        kind: ClickKind,
        bbox: BoxJson,
        edge_click: u64,
    ) -> Result<u64, ApiError> {
        let click_id = match &self.flight {
            Some(log) => {
                let click = flight::Acknowledged {
                    edge: link.id().to_string(),
                    frame_id: point.frame_id,
                    x: point.x,
                    y: point.y,
                    kind,
                    bbox,
                    edge_click,
                };
                log.click(click).await?.0 as u64
            }
            None => self.next_click_id(),
        };
        link.push_click(Acknowledged {
            click_id,
            frame_id: point.frame_id,
            edge_click,
        });
        self.fleet.announce(Event::Click(ClickEvent {
            edge: link.id().to_string(),
            click_id,
            frame_id: point.frame_id,
            kind,
            bbox: Some(bbox),
        }));
        Ok(click_id)
    }
}
