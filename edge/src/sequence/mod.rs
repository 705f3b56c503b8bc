//! Sequence folders: the one on-disk format for time-ordered video.
//!
//! The layout is OTB's (and UAV123's once unpacked per sequence), so public
//! single-target sequences load as they are:
//!
//! ```text
//! DIR/img/            frames in time order (.jpg .jpeg .png), sorted by file name
//! DIR/groundtruth.txt one `x,y,w,h` line per frame (comma, tab or spaces);
//!                     `NaN,NaN,NaN,NaN` or `0,0,0,0` for a frame without the target
//!                     (`groundtruth_rect.txt` is accepted as the same file)
//! DIR/scenario.json   optional metadata
//! DIR/lookalikes.txt  optional, rendered scenarios: one line per frame with
//!                     the boxes of the target's look-alikes, `x,y,w,h;x,y,w,h`
//!                     (empty where none is visible)
//! ```
//!
//! [`Sequence::open`] checks the whole folder up front (every frame file exists
//! and has a readable image header, the ground truth parses and has one line
//! per frame) but decodes pixels only when a frame is asked for, keeping a few
//! recent frames in a bounded cache. [`SequenceWriter`] writes the same layout.

mod frame_range;
mod groundtruth;
mod reader;
mod writer;

pub use frame_range::{FrameRange, FrameRangeError};
pub use groundtruth::{format_groundtruth_line, format_lookalikes_line, parse_groundtruth, parse_lookalikes};
pub use reader::Sequence;
pub use writer::{encode_jpeg, JpegError, SequenceWriter};

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// File names inside a sequence folder.
pub const IMG_DIR: &str = "img";
/// The ground-truth file the writer produces.
pub const GROUNDTRUTH: &str = "groundtruth.txt";
/// OTB's other name for the ground-truth file, accepted by the reader.
pub const GROUNDTRUTH_RECT: &str = "groundtruth_rect.txt";
/// The optional metadata file.
pub const METADATA: &str = "scenario.json";
/// The optional file of the look-alikes' boxes.
pub const LOOKALIKES: &str = "lookalikes.txt";

/// The optional `scenario.json` of a sequence folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// Scenario name, e.g. `car-chaser`.
    pub name: String,
    /// Seed the scenario was rendered with.
    pub seed: u64,
    /// `train` or `test`.
    pub phase: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Number of frames.
    pub frames: usize,
}

/// Why a sequence folder could not be read or written. Every variant names
/// the file and, where there is one, the line.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    /// The folder or its `img/` subfolder is missing or unreadable.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// `img/` holds no frame.
    #[error("{0}: no frames (.jpg, .jpeg or .png) found")]
    NoFrames(PathBuf),
    /// Neither `groundtruth.txt` nor `groundtruth_rect.txt` exists, and the
    /// reader needs the target's boxes (to score or train).
    #[error("{0}: no groundtruth.txt or groundtruth_rect.txt, which scoring and training need")]
    NoGroundTruth(PathBuf),
    /// The folder given is a folder of frames, not a sequence folder holding
    /// one in `img/`.
    #[error("{path} holds the frames themselves; pass the sequence folder that holds img/: {parent}")]
    FramesFolder {
        /// The folder given.
        path: PathBuf,
        /// Its parent, the sequence folder meant.
        parent: PathBuf,
    },
    /// A `--frames` range outside the folder's frames.
    #[error("{path}: frames {range} asked for, the folder has frames 1..{len}")]
    Frames {
        /// The sequence folder.
        path: PathBuf,
        /// The range asked for.
        range: FrameRange,
        /// Frames in the folder.
        len: usize,
    },
    /// A frame file could not be decoded (or its header read).
    #[error("{path}: unreadable frame: {source}")]
    Frame {
        /// The frame file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// A frame could not be encoded.
    #[error("{path}: cannot encode frame: {source}")]
    Encode {
        /// The frame file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: jpeg_encoder::EncodingError,
    },
    /// A frame is too large for JPEG.
    #[error("{path}: a {width}x{height} frame; JPEG holds at most 65535 pixels a side")]
    TooLarge {
        /// The frame file.
        path: PathBuf,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
    },
    /// A frame has a different size from the first frame.
    #[error("{path}: frame is {got_w}x{got_h}, the sequence is {want_w}x{want_h}")]
    FrameSize {
        /// The frame file.
        path: PathBuf,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The first frame's width.
        want_w: u32,
        /// The first frame's height.
        want_h: u32,
    },
    /// A ground-truth line is malformed.
    #[error("{path}:{line}: {message}")]
    GroundTruth {
        /// The ground-truth file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A ground-truth file (the target's or the look-alikes') has a different
    /// number of lines from the frames.
    #[error("{path}:{lines}: {lines} ground-truth lines for {frames} frames")]
    LineCount {
        /// The ground-truth file.
        path: PathBuf,
        /// Lines found.
        lines: usize,
        /// Frames found.
        frames: usize,
    },
    /// `scenario.json` is not valid metadata.
    #[error("{path}: invalid metadata: {source}")]
    Metadata {
        /// The metadata file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A frame index past the end was asked for.
    #[error("{path}: frame index {index} out of range (0..{len})")]
    Index {
        /// The sequence folder.
        path: PathBuf,
        /// The index asked for (0-based).
        index: usize,
        /// Number of frames.
        len: usize,
    },
}

impl SequenceError {
    /// Refuses a ground-truth file of `path` with `lines` lines for `frames` frames.
    pub(crate) fn check_line_count(path: &std::path::Path, lines: usize, frames: usize) -> Result<(), Self> {
        if lines == frames {
            return Ok(());
        }
        Err(SequenceError::LineCount {
            path: path.to_path_buf(),
            lines,
            frames,
        })
    }

    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| SequenceError::Io { path, source }
    }
}
