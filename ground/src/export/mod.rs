//! A flight's labels as a detection data set: every frame the edges trained
//! on with the target's box, in one of three standard layouts.
//!
//! - [`Format::Coco`]: `annotations.json` (COCO: `images`, `annotations`
//!   with `bbox` `[x, y, w, h]`, `categories`) and `images/NAME.jpg`;
//! - [`Format::Voc`]: Pascal VOC, `JPEGImages/NAME.jpg`,
//!   `Annotations/NAME.xml` (1-based inclusive pixel corners) and
//!   `ImageSets/Main/train.txt`;
//! - [`Format::Yolo`]: `images/NAME.jpg`, `labels/NAME.txt` (`0 cx cy w h`,
//!   normalised by the frame's size) and `classes.txt`.
//!
//! Each trained frame is one image with one object of the one class,
//! `target`. Frames of undone clicks are left out ([`Journal::kept_frames`]),
//! and so are negative clicks' frames: their region is "not the target",
//! not an object. A box is clipped to its frame; a frame whose box has
//! less than a pixel left inside is skipped (counted in
//! [`Summary::skipped`]).
//!
//! The files go to a [`Sink`]: a folder ([`to_dir`]) or a zip in memory
//! ([`to_zip`], for the page's download button), the same files either way.

mod coco;
mod sink;
mod voc;
mod yolo;

pub use sink::{DirSink, Sink, ZipSink};

use crate::journal::{BBox, FlightId, FrameKind, Journal, JournalError, StoredFrame};
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The one class every export names.
pub const CLASS: &str = "target";

/// An export's layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// COCO JSON.
    Coco,
    /// Pascal VOC XML.
    Voc,
    /// YOLO txt.
    Yolo,
}

impl Format {
    /// Every format.
    pub const ALL: [Format; 3] = [Format::Coco, Format::Voc, Format::Yolo];

    /// Its name on the command line and in the API (`coco`, `voc`, `yolo`).
    pub fn as_str(self) -> &'static str {
        match self {
            Format::Coco => "coco",
            Format::Voc => "voc",
            Format::Yolo => "yolo",
        }
    }
}

impl FromStr for Format {
    type Err = ExportError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Format::ALL
            .into_iter()
            .find(|f| f.as_str() == s)
            .ok_or_else(|| ExportError::UnknownFormat(s.to_string()))
    }
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Not `coco`, `voc` or `yolo`.
    #[error("unknown export format {0:?}: give coco, voc or yolo")]
    UnknownFormat(String),
    /// Reading the journal failed.
    #[error(transparent)]
    Journal(#[from] JournalError),
    /// The output folder already holds files.
    #[error("{0} is not empty: export into a new or empty folder")]
    NotEmpty(PathBuf),
    /// Writing a file failed.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// Writing the zip failed.
    #[error("writing the zip: {0}")]
    Zip(#[from] zip::result::ZipError),
}

/// What an export wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// Images (one object each).
    pub images: usize,
    /// Negative clicks' frames left out.
    pub negatives: usize,
    /// Frames whose box lay outside the frame.
    pub skipped: usize,
}

/// One image of the data set and its object.
pub(crate) struct Label<'a> {
    /// The file name without extension, unique in the flight.
    pub name: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// The target's box, inside the frame.
    pub bbox: BBox,
    /// The frame as JPEG.
    pub jpeg: &'a [u8],
}

impl<'a> Label<'a> {
    /// The label of `stored`, unless its box misses the frame.
    fn of(stored: &'a StoredFrame) -> Option<Self> {
        let f = &stored.frame;
        let bbox = clip(f.bbox, f.width as f64, f.height as f64)?;
        // The ground id may hold any character; file names keep a safe few.
        let edge: String = f
            .edge
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        Some(Label {
            name: format!("{edge}_{:06}_frame{}", stored.id, f.frame_id),
            width: f.width,
            height: f.height,
            bbox,
            jpeg: &f.jpeg,
        })
    }
}

/// `b` clipped to a `width` x `height` frame, unless less than a pixel of
/// it is left either way.
fn clip(b: BBox, width: f64, height: f64) -> Option<BBox> {
    let (x0, y0) = (b.x.max(0.0), b.y.max(0.0));
    let (x1, y1) = ((b.x + b.w).min(width), (b.y + b.h).min(height));
    (x1 - x0 >= 1.0 && y1 - y0 >= 1.0).then_some(BBox {
        x: x0,
        y: y0,
        w: x1 - x0,
        h: y1 - y0,
    })
}

/// One layout's files, written as the frames come.
trait Layout {
    /// Writes `label`'s image and whatever goes with it.
    fn add(&mut self, sink: &mut dyn Sink, label: &Label<'_>) -> Result<(), ExportError>;
    /// Writes the files that list every image.
    fn finish(&mut self, sink: &mut dyn Sink) -> Result<(), ExportError>;
}

/// Writes `flight`'s labels in `format` into `sink`, one frame in memory
/// at a time.
pub fn export(
    journal: &Journal,
    flight: FlightId,
    format: Format,
    sink: &mut dyn Sink,
) -> Result<Summary, ExportError> {
    let mut layout: Box<dyn Layout> = match format {
        Format::Coco => Box::new(coco::Coco::new(flight)),
        Format::Voc => Box::new(voc::Voc::default()),
        Format::Yolo => Box::new(yolo::Yolo),
    };
    let mut summary = Summary::default();
    journal.kept_frames(flight, |stored| {
        if stored.frame.kind == FrameKind::Negative {
            summary.negatives += 1;
            return Ok(());
        }
        match Label::of(&stored) {
            Some(label) => {
                layout.add(sink, &label)?;
                summary.images += 1;
            }
            None => summary.skipped += 1,
        }
        Ok::<_, ExportError>(())
    })?;
    layout.finish(sink)?;
    Ok(summary)
}

/// [`export`] into the folder `dir` (created if needed; it must be empty).
pub fn to_dir(
    journal: &Journal,
    flight: FlightId,
    format: Format,
    dir: &Path,
) -> Result<Summary, ExportError> {
    let mut sink = DirSink::new(dir)?;
    export(journal, flight, format, &mut sink)
}

/// [`export`] into a zip archive in memory: its bytes.
pub fn to_zip(
    journal: &Journal,
    flight: FlightId,
    format: Format,
) -> Result<(Vec<u8>, Summary), ExportError> {
    let mut sink = ZipSink::new();
    let summary = export(journal, flight, format, &mut sink)?;
    Ok((sink.finish()?, summary))
}

#[cfg(test)]
mod tests;
