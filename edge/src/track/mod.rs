//! Single-target tracking: the [`Tracker`] interface, Median Flow as its
//! first implementation, and the contract's scripted user ([`scripted_user`]).
//!
//! - [`pyramid`]: grey conversion and the Gaussian pyramid, built once per frame;
//! - [`lucas_kanade`]: sparse pyramidal optical flow;
//! - [`median_flow`]: the Median Flow tracker;
//! - [`mod@follow`]: a target followed from one box, no user (unlabelled footage);
//! - [`scripted_user`]: a sequence replayed through any tracker with the paper's clicker
//!   (or with restarts at fixed intervals, to compare trackers on the same frames).

pub mod follow;
pub mod lucas_kanade;
pub mod median_flow;
pub mod pyramid;
pub mod scripted_user;
#[cfg(test)]
mod test_frames;

pub use follow::follow;
pub use median_flow::{MedianFlow, MedianFlowParams};
pub use scripted_user::{replay, replay_with, FrameRecord, Replay, ReplayError, Restart};

use crate::geometry::BBox;
use image::RgbImage;
use serde::Serialize;

/// A tracker follows one target from frame to frame.
pub trait Tracker {
    /// Starts following `target` (pixels, the frame's own resolution) from
    /// `frame`, forgetting any earlier target. Fails when the box cannot be
    /// tracked (degenerate, or mostly outside the frame).
    fn init(&mut self, frame: &RgbImage, target: BBox) -> Result<(), TrackFailure>;

    /// Follows the target onto `frame`, the next frame in time, and returns
    /// its box there, or why the tracker lost it.
    fn update(&mut self, frame: &RgbImage) -> Result<BBox, TrackFailure>;
}

/// Why a tracker gave no box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum TrackFailure {
    /// `update` before any successful `init`.
    #[error("the tracker was not initialised")]
    NotInitialised,
    /// The frame's size differs from the frame the tracker was started on.
    #[error("frame is {}x{}, the tracker was started on {}x{}", got.0, got.1, expected.0, expected.1)]
    FrameSize {
        /// The size the tracker was started on.
        expected: (usize, usize),
        /// The new frame's size.
        got: (usize, usize),
    },
    /// No tracked point passed the forward-backward and correlation filters.
    #[error("no tracked point survived the filters")]
    NoPoints,
    /// The points' displacements disagree with the box's (median distance
    /// from the box displacement above the threshold).
    #[error("points move incoherently (median residual {median_px:.1} px)")]
    Residual {
        /// The median residual displacement in pixels.
        median_px: f32,
    },
    /// The forward-backward errors predict a failure (their median is above
    /// the threshold).
    #[error("tracking is unreliable (median forward-backward error {fb_median:.1} px)")]
    Unreliable {
        /// The median forward-backward error in pixels.
        fb_median: f32,
    },
    /// The box's size changed implausibly in one frame (the points' pairwise
    /// distances were measured on different objects).
    #[error("the box's size changed {ratio:.2}x in one frame")]
    Zoom {
        /// New size over old.
        ratio: f32,
    },
    /// The box is (mostly) outside the frame.
    #[error("the box left the frame")]
    LeftFrame,
    /// The box is empty, not finite or smaller than the tracker can follow.
    #[error("the box degenerated")]
    Degenerate,
}

impl TrackFailure {
    /// Whether the optical flow lost the target (its points, their
    /// coherence or the box's scale), rather than the box leaving the frame,
    /// degenerating, or a misuse.
    pub fn is_flow(&self) -> bool {
        matches!(
            self,
            Self::NoPoints | Self::Residual { .. } | Self::Unreliable { .. } | Self::Zoom { .. }
        )
    }
}
