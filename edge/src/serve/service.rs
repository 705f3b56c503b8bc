//! The tonic service `clickbait.v1.Edge`: one handler per RPC, reading like
//! the protocol. Handlers never do CPU work on the async executor: the
//! engine, the trainer and the encoders run on their own threads or in
//! `spawn_blocking`. Each stream is a task holding a permit of
//! [`EdgeState::streams`], fed from a broadcast and ended by the client
//! leaving, the broadcast closing or the shutdown.

use super::pipeline::{Command, Update};
use super::{transfer, EdgeState, Report, ServeError, Shutdown};
use crate::engine::background::TrainingCounters;
use crate::engine::live::Clicked;
use crate::engine::{RoundOutcome, State};
use crate::geometry::BBox;
use crate::sequence::encode_jpeg;
use clickbait_proto::v1 as pb;
use pb::edge_server::{Edge, EdgeServer};
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::UNIX_EPOCH;
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::StreamExt;
use tonic::{Request, Response, Status, Streaming};

/// Checkpoint chunks sent per message.
const CHUNK: usize = 64 * 1024;
/// The largest checkpoint an upload may announce.
const MAX_UPLOAD: u64 = 256 * 1024 * 1024;
/// Messages a stream buffers for a slow client before it lags.
const STREAM_BUFFER: usize = 4;
/// JPEG quality of `Frames` when the request leaves it 0.
const DEFAULT_QUALITY: u8 = 80;

/// The service over the shared state.
#[derive(Clone)]
pub struct EdgeService {
    state: Arc<EdgeState>,
}

impl EdgeService {
    /// The service for `state`, ready for tonic's router.
    pub fn server(state: Arc<EdgeState>) -> EdgeServer<Self> {
        EdgeServer::new(Self { state })
    }
}

/// How a server is reached and guarded.
pub struct Listen {
    /// The bound socket.
    pub listener: tokio::net::TcpListener,
    /// The bearer token every call needs, if any.
    pub token: Option<String>,
    /// The TLS identity (certificate and key, PEM), if TLS is on.
    pub tls: Option<tonic::transport::Identity>,
}

/// Serves `state` (the Edge service and reflection) on `listen` until
/// `shutdown`.
pub async fn serve(state: Arc<EdgeState>, listen: Listen) -> Result<(), tonic::transport::Error> {
    let mut shutdown = state.shutdown.clone();
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .expect("the built-in descriptor set is valid");
    let reflection_alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()
        .expect("the built-in descriptor set is valid");
    let mut builder = tonic::transport::Server::builder();
    if let Some(identity) = listen.tls {
        builder = builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))?;
    }
    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listen.listener);
    builder
        .layer(tonic::service::InterceptorLayer::new(super::auth::bearer(
            listen.token,
        )))
        .add_service(EdgeService::server(state))
        .add_service(reflection)
        .add_service(reflection_alpha)
        .serve_with_incoming_shutdown(incoming, async move { shutdown.wait().await })
        .await
}

/// Binds `addr` for [`serve`].
pub async fn bind(addr: SocketAddr) -> std::io::Result<(tokio::net::TcpListener, SocketAddr)> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let local = listener.local_addr()?;
    Ok((listener, local))
}

type Stream<T> = Pin<Box<dyn tokio_stream::Stream<Item = Result<T, Status>> + Send>>;

#[tonic::async_trait]
impl Edge for EdgeService {
    async fn status(&self, _: Request<pb::StatusRequest>) -> Result<Response<pb::StatusReply>, Status> {
        let s = &self.state;
        let snapshot = s.pipeline.snapshot();
        let (oldest, newest) = snapshot.ring.unwrap_or_default();
        Ok(Response::new(pb::StatusReply {
            name: s.identity.name.clone(),
            id: s.identity.id.clone(),
            model: s.model.name().to_string(),
            model_version: s.pipeline.training().published().version(),
            device: s.device.clone(),
            frame_width: s.frame_size.0,
            frame_height: s.frame_size.1,
            counters: Some(counters(s, &snapshot.engine)),
            state: engine_state(snapshot.state.unwrap_or(State::Waiting)).into(),
            training_paused: s.pipeline.training().paused(),
            newest_frame_id: newest,
            oldest_frame_id: oldest,
            source: s.source.clone(),
            video: Some(video_stats(&s.pipeline.video().stats())),
        }))
    }

    type SubscribeStream = Stream<pb::FrameUpdate>;

    async fn subscribe(
        &self,
        _: Request<pb::SubscribeRequest>,
    ) -> Result<Response<Self::SubscribeStream>, Status> {
        let state = self.state.clone();
        let updates = self.state.pipeline.subscribe();
        relay(&self.state, updates, move |update: Arc<Update>| {
            let message = frame_update(&state, &update);
            async move { Ok(message) }
        })
    }

    async fn click(&self, request: Request<pb::ClickRequest>) -> Result<Response<pb::ClickReply>, Status> {
        let pb::ClickRequest { frame_id, x, y } = request.into_inner();
        check_point(x, y)?;
        let (reply, answer) = oneshot::channel();
        self.state
            .pipeline
            .command(Command::Click {
                frame: frame_id,
                x,
                y,
                reply,
            })
            .map_err(ServeError::from)?;
        let Clicked {
            step, target, click, ..
        } = answer
            .await
            .map_err(|_| ServeError::Stopped)?
            .map_err(ServeError::from)?;
        let round = match step.round {
            RoundOutcome::Started(_) => "started",
            RoundOutcome::Held(_) => "queued",
            RoundOutcome::Dropped | RoundOutcome::Skipped | RoundOutcome::NoEvent => "dropped",
        };
        let state = match step.tracker {
            Some(Ok(_)) => State::Tracking,
            _ => State::Waiting,
        };
        Ok(Response::new(pb::ClickReply {
            bbox: Some(bounding_box(target)),
            state: engine_state(state).into(),
            round: round.into(),
            click,
        }))
    }

    async fn negative_click(
        &self,
        request: Request<pb::ClickRequest>,
    ) -> Result<Response<pb::NegativeClickReply>, Status> {
        let pb::ClickRequest { frame_id, x, y } = request.into_inner();
        check_point(x, y)?;
        let (reply, answer) = oneshot::channel();
        self.state
            .pipeline
            .command(Command::NegativeClick {
                frame: frame_id,
                x,
                y,
                reply,
            })
            .map_err(ServeError::from)?;
        let (click, region) = answer
            .await
            .map_err(|_| ServeError::Stopped)?
            .map_err(ServeError::from)?;
        Ok(Response::new(pb::NegativeClickReply {
            region: Some(bounding_box(region)),
            click: click.number,
        }))
    }

    async fn stop_tracking(
        &self,
        _: Request<pb::StopTrackingRequest>,
    ) -> Result<Response<pb::EngineReply>, Status> {
        let (reply, answer) = oneshot::channel();
        self.state
            .pipeline
            .command(Command::StopTracking(reply))
            .map_err(ServeError::from)?;
        let state = answer.await.map_err(|_| ServeError::Stopped)?;
        Ok(Response::new(pb::EngineReply {
            state: engine_state(state).into(),
        }))
    }

    async fn pause_training(
        &self,
        _: Request<pb::PauseTrainingRequest>,
    ) -> Result<Response<pb::TrainingReply>, Status> {
        Ok(Response::new(self.set_paused(true)))
    }

    async fn resume_training(
        &self,
        _: Request<pb::ResumeTrainingRequest>,
    ) -> Result<Response<pb::TrainingReply>, Status> {
        Ok(Response::new(self.set_paused(false)))
    }

    async fn reset(&self, _: Request<pb::ResetRequest>) -> Result<Response<pb::TrainingReply>, Status> {
        let training = self.state.pipeline.training();
        let version = training.reset().await.map_err(ServeError::from)?;
        Ok(Response::new(pb::TrainingReply {
            paused: training.paused(),
            model_version: version,
        }))
    }

    type DownloadCheckpointStream = Stream<pb::CheckpointChunk>;

    async fn download_checkpoint(
        &self,
        _: Request<pb::DownloadCheckpointRequest>,
    ) -> Result<Response<Self::DownloadCheckpointStream>, Status> {
        let (weights, rounds) = self
            .state
            .pipeline
            .training()
            .weights()
            .await
            .map_err(ServeError::from)?;
        let model = self.state.model;
        let bytes = blocking(move || transfer::encode(&weights, model, rounds))
            .await?
            .map_err(ServeError::from)?;
        let (size, crc) = (bytes.len() as u64, crc32fast::hash(&bytes));
        let chunks: Vec<Result<pb::CheckpointChunk, Status>> = bytes
            .chunks(CHUNK)
            .enumerate()
            .map(|(i, data)| {
                Ok(pb::CheckpointChunk {
                    data: data.to_vec(),
                    total_size: if i == 0 { size } else { 0 },
                    crc32: if i == 0 { crc } else { 0 },
                })
            })
            .collect();
        let stream: Self::DownloadCheckpointStream = Box::pin(tokio_stream::iter(chunks));
        Ok(Response::new(stream))
    }

    async fn upload_checkpoint(
        &self,
        request: Request<Streaming<pb::CheckpointChunk>>,
    ) -> Result<Response<pb::UploadCheckpointReply>, Status> {
        let mut chunks = request.into_inner();
        let first = chunks
            .next()
            .await
            .ok_or(ServeError::Checkpoint(transfer::TransferError::Unannounced))??;
        let (size, crc) = (first.total_size, first.crc32);
        if size == 0 {
            return Err(ServeError::Checkpoint(transfer::TransferError::Unannounced).into());
        }
        if size > MAX_UPLOAD {
            return Err(ServeError::InvalidArgument(format!(
                "{size} bytes announced, at most {MAX_UPLOAD} accepted"
            ))
            .into());
        }
        let mut bytes = first.data;
        while let Some(chunk) = chunks.next().await {
            bytes.extend_from_slice(&chunk?.data);
            if bytes.len() as u64 > size {
                break;
            }
        }
        transfer::check_received(&bytes, size, crc).map_err(ServeError::from)?;
        let state = self.state.clone();
        let (weights, rounds) =
            blocking(move || transfer::decode(&bytes, state.model, &state.shapes, &candle_core::Device::Cpu))
                .await?
                .map_err(ServeError::from)?;
        let version = self
            .state
            .pipeline
            .training()
            .load(weights)
            .await
            .map_err(ServeError::from)?;
        Ok(Response::new(pb::UploadCheckpointReply {
            model_version: version,
            rounds,
        }))
    }

    type TrainingReportsStream = Stream<pb::TrainingReport>;

    async fn training_reports(
        &self,
        _: Request<pb::TrainingReportsRequest>,
    ) -> Result<Response<Self::TrainingReportsStream>, Status> {
        let state = self.state.clone();
        let reports = self.state.reports.subscribe();
        relay(&self.state, reports, move |report: Report| {
            let counters = counters(&state, &state.pipeline.snapshot().engine);
            async move { Ok(training_report(report, counters)) }
        })
    }

    type FramesStream = Stream<pb::JpegFrame>;

    async fn frames(
        &self,
        request: Request<pb::FramesRequest>,
    ) -> Result<Response<Self::FramesStream>, Status> {
        let quality = match request.into_inner().quality {
            0 => DEFAULT_QUALITY,
            q @ 1..=100 => q as u8,
            q => return Err(ServeError::InvalidArgument(format!("JPEG quality {q}: give 1 to 100")).into()),
        };
        let updates = self.state.pipeline.subscribe();
        relay(&self.state, updates, move |update: Arc<Update>| async move {
            let frame = update.seen.frame.clone();
            let jpeg = blocking(move || {
                let mut jpeg = Vec::new();
                encode_jpeg(&frame.image, quality, &mut jpeg).map(|()| jpeg)
            })
            .await?
            .map_err(|e| Status::internal(format!("encoding frame {}: {e}", update.seen.frame.id)))?;
            Ok(pb::JpegFrame {
                frame_id: update.seen.frame.id,
                timestamp_us: micros(update.seen.frame.timestamp),
                jpeg,
            })
        })
    }

    async fn offer(&self, request: Request<pb::OfferRequest>) -> Result<Response<pb::OfferReply>, Status> {
        let offer = request.into_inner().sdp;
        let answer = self
            .state
            .pipeline
            .video()
            .connect(offer)
            .await
            .map_err(ServeError::from)?;
        Ok(Response::new(pb::OfferReply { sdp: answer }))
    }

    async fn undo_click(
        &self,
        _: Request<pb::UndoClickRequest>,
    ) -> Result<Response<pb::UndoClickReply>, Status> {
        let (reply, answer) = oneshot::channel();
        self.state
            .pipeline
            .command(Command::Undo(reply))
            .map_err(ServeError::from)?;
        let (undone, state) = answer
            .await
            .map_err(|_| ServeError::Stopped)?
            .map_err(ServeError::from)?;
        // The engine has queued the rewind: wait for its model version.
        let version = self
            .state
            .pipeline
            .training()
            .settled()
            .await
            .map_err(ServeError::from)?;
        Ok(Response::new(pb::UndoClickReply {
            model_version: version,
            state: engine_state(state).into(),
            click: undone.click.number,
            negative: undone.click.negative,
        }))
    }
}

impl EdgeService {
    fn set_paused(&self, paused: bool) -> pb::TrainingReply {
        let training = self.state.pipeline.training();
        training.set_paused(paused);
        pb::TrainingReply {
            paused,
            model_version: training.published().version(),
        }
    }
}

/// Runs CPU work `f` off the async workers.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, Status> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Status::internal(format!("a worker task failed: {e}")))
}

/// A stream of `map`ped broadcast items for one client, as a task holding
/// a stream permit. A client that falls behind skips the oldest items
/// (counted in [`EdgeState::lagged`]).
fn relay<T, U, F, Fut>(
    state: &Arc<EdgeState>,
    mut items: broadcast::Receiver<T>,
    mut map: F,
) -> Result<Response<Stream<U>>, Status>
where
    T: Clone + Send + 'static,
    U: Send + 'static,
    F: FnMut(T) -> Fut + Send + 'static,
    Fut: Future<Output = Result<U, Status>> + Send,
{
    let permit =
        state.streams.clone().try_acquire_owned().map_err(|_| {
            Status::resource_exhausted(format!("at most {} streams at once", super::MAX_STREAMS))
        })?;
    let (tx, rx) = mpsc::channel(STREAM_BUFFER);
    let state = state.clone();
    let mut shutdown: Shutdown = state.shutdown.clone();
    tokio::spawn(async move {
        let _permit = permit;
        loop {
            let item = tokio::select! {
                _ = shutdown.wait() => break,
                _ = tx.closed() => break,
                item = items.recv() => item,
            };
            match item {
                Ok(item) => {
                    let message = map(item).await;
                    let failed = message.is_err();
                    // A failed send means the client left.
                    if tx.send(message).await.is_err() || failed {
                        break;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(skipped)) => {
                    state.lagged.fetch_add(skipped, Ordering::Relaxed);
                }
                Err(broadcast::error::RecvError::Closed) => break,
            }
        }
    });
    let stream: Stream<U> = Box::pin(ReceiverStream::new(rx));
    Ok(Response::new(stream))
}

/// A click, positive or negative, must be a point: NaN or infinite
/// coordinates are refused before they reach the engine.
fn check_point(x: f64, y: f64) -> Result<(), ServeError> {
    if x.is_finite() && y.is_finite() {
        Ok(())
    } else {
        Err(ServeError::InvalidArgument(format!(
            "click ({x}, {y}) is not a point"
        )))
    }
}

fn micros(t: std::time::SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64)
}

fn bounding_box(b: BBox) -> pb::BoundingBox {
    pb::BoundingBox {
        x: b.x,
        y: b.y,
        w: b.w,
        h: b.h,
    }
}

fn engine_state(state: State) -> pb::EngineState {
    match state {
        State::Waiting => pb::EngineState::Waiting,
        State::Tracking => pb::EngineState::Tracking,
    }
}

/// Every counter of the server, with the engine's as of `engine`.
fn counters(state: &EdgeState, engine: &crate::engine::Counters) -> pb::Counters {
    let p = &state.pipeline;
    let TrainingCounters {
        started,
        finished,
        failed,
        replaced,
    } = p.training().counters();
    let (dropped_capture, dropped_engine) = p.dropped();
    pb::Counters {
        captured: p.counters().captured.load(Ordering::Relaxed),
        frames: engine.frames,
        clicks: engine.annotations,
        rounds_started: started,
        rounds_finished: finished,
        round_errors: failed,
        events_dropped: engine.dropped,
        clicks_replaced: replaced,
        frames_dropped_capture: dropped_capture,
        frames_dropped_engine: dropped_engine,
        lagged: state.lagged.load(Ordering::Relaxed),
        tracker_failures: p.counters().tracker_failures.load(Ordering::Relaxed),
        negative_clicks: engine.negatives,
        clicks_undone: engine.undone,
    }
}

fn video_stats(stats: &crate::stream::StreamStats) -> pb::VideoStats {
    pb::VideoStats {
        viewers: stats.viewers as u32,
        frames_encoded: stats.frames_encoded,
        frames_dropped: stats.frames_dropped,
    }
}

fn frame_update(state: &EdgeState, update: &Update) -> pb::FrameUpdate {
    let frame = &update.seen.frame;
    let (tracker, failure) = match update.tracker {
        Some(Ok(b)) => (Some(bounding_box(b)), String::new()),
        Some(Err(e)) => (None, e.to_string()),
        None => (None, String::new()),
    };
    pb::FrameUpdate {
        frame_id: frame.id,
        timestamp_us: micros(frame.timestamp),
        detections: update
            .seen
            .detections
            .iter()
            .map(|d| pb::Detection {
                bbox: Some(bounding_box(d.bbox)),
                score: d.score,
            })
            .collect(),
        tracker,
        tracker_failure: failure,
        state: engine_state(update.state).into(),
        trained: update.trained,
        counters: Some(counters(state, &update.engine)),
        model_version: update.version,
    }
}

fn training_report(report: Report, counters: pb::Counters) -> pb::TrainingReport {
    match report {
        Report::Round(r) => pb::TrainingReport {
            round: r.round,
            loss: r.loss.map_or(f64::NAN, f64::from),
            model_version: r.version,
            duration_ms: r.duration.as_secs_f64() * 1e3,
            error: r.error.unwrap_or_default(),
            clicked: r.clicked,
            counters: Some(counters),
            ap: None,
        },
        Report::Evaluated { version, ap } => pb::TrainingReport {
            model_version: version,
            counters: Some(counters),
            ap: Some(ap),
            ..Default::default()
        },
    }
}
