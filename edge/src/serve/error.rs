//! The server's errors and their one mapping onto gRPC status codes.

use super::inbox::Refused;
use super::transfer::TransferError;
use crate::engine::background::TrainingError;
use crate::engine::live::ClickError;
use crate::engine::{EngineError, NothingToUndo};
use crate::segment::SegmentError;
use crate::stream::StreamError;
use tonic::{Code, Status};

/// Why a request failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A click could not be applied.
    #[error(transparent)]
    Click(#[from] ClickError),
    /// There was no click to undo.
    #[error(transparent)]
    Undo(#[from] NothingToUndo),
    /// The engine's command queue refused the request.
    #[error("engine: {0}")]
    Queue(#[from] Refused),
    /// The training worker failed or stopped.
    #[error(transparent)]
    Training(#[from] TrainingError),
    /// An uploaded checkpoint was refused.
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] TransferError),
    /// A WebRTC viewer could not be connected.
    #[error("video: {0}")]
    Stream(#[from] StreamError),
    /// The request is malformed.
    #[error("{0}")]
    InvalidArgument(String),
    /// A thread the request waited on went away (the server is stopping).
    #[error("the server is shutting down")]
    Stopped,
}

impl From<ServeError> for Status {
    fn from(e: ServeError) -> Self {
        let code = match &e {
            ServeError::Click(ClickError::Frame(_)) => Code::NotFound,
            ServeError::Click(ClickError::Engine(EngineError::Segment { source, .. })) => match source {
                SegmentError::OutsideFrame { .. } => Code::InvalidArgument,
                SegmentError::Tensor(_) => Code::Internal,
            },
            ServeError::Click(ClickError::Engine(_)) => Code::Internal,
            ServeError::Click(ClickError::OutsideFrame { .. }) => Code::InvalidArgument,
            ServeError::Click(ClickError::NoDetection { .. }) | ServeError::Undo(_) => {
                Code::FailedPrecondition
            }
            ServeError::Queue(Refused::Full) => Code::ResourceExhausted,
            ServeError::Queue(Refused::Closed) | ServeError::Stopped => Code::Unavailable,
            ServeError::Training(TrainingError::Stopped) => Code::Unavailable,
            ServeError::Training(TrainingError::Tensor(_)) => Code::Internal,
            ServeError::Checkpoint(TransferError::OtherModel { .. } | TransferError::Mismatch(_)) => {
                Code::FailedPrecondition
            }
            ServeError::Checkpoint(TransferError::Serialise(_)) => Code::Internal,
            ServeError::Checkpoint(_) | ServeError::InvalidArgument(_) => Code::InvalidArgument,
            ServeError::Stream(StreamError::TooManyViewers(_)) => Code::ResourceExhausted,
            ServeError::Stream(StreamError::Sdp(_)) => Code::InvalidArgument,
            ServeError::Stream(StreamError::Timeout(_)) => Code::DeadlineExceeded,
            ServeError::Stream(StreamError::Closed) => Code::Unavailable,
            ServeError::Stream(
                StreamError::InvalidConfig(_)
                | StreamError::Codec(_)
                | StreamError::Thread(_)
                | StreamError::WebRtc(_),
            ) => Code::Internal,
        };
        Status::new(code, e.to_string())
    }
}
