//! Live frame sources for the edge server: the built-in scenario rendered
//! and replayed in real time (the default, so `serve` needs no files), a
//! sequence folder replayed at a frame rate, looping, and (by the contract)
//! an RTSP/H.264 camera ([`rtsp`]).
//!
//! A source hands out images; the capture loop gives them identity
//! ([`Frame`]): ids count up from 0, one per image the source produced, so a
//! replayed folder's frame id modulo its length is the frame's 0-based index
//! in the folder.

pub mod rtsp;

use crate::scenario::{Phase, Scenario, ScenarioError, ScenarioName, ScenarioSpec, DEFAULT_SEED};
use crate::sequence::{encode_jpeg, JpegError, Sequence, SequenceError};
use image::RgbImage;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

/// One captured frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Its id: 0 for the first frame captured, then one more per frame.
    pub id: u64,
    /// When it was captured.
    pub timestamp: SystemTime,
    /// The image, shared by every stage that looks at it.
    pub image: Arc<RgbImage>,
}

/// Which source `serve --source SPEC` names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SourceSpec {
    /// `scenario:car-chaser` or `scenario:person-finder`: the scenario's
    /// train phase, rendered once and replayed.
    Scenario(ScenarioName),
    /// A sequence folder's path.
    Folder(PathBuf),
    /// An `rtsp://` URL.
    Rtsp(String),
}

impl Default for SourceSpec {
    fn default() -> Self {
        SourceSpec::Scenario(ScenarioName::PersonFinder)
    }
}

impl std::str::FromStr for SourceSpec {
    type Err = SourceError;

    fn from_str(spec: &str) -> Result<Self, SourceError> {
        if let Some(name) = spec.strip_prefix("scenario:") {
            return ScenarioName::ALL
                .into_iter()
                .find(|n| n.as_str() == name)
                .map(SourceSpec::Scenario)
                .ok_or_else(|| SourceError::UnknownScenario(name.to_string()));
        }
        if spec.starts_with("rtsp://") {
            return Ok(SourceSpec::Rtsp(spec.to_string()));
        }
        Ok(SourceSpec::Folder(spec.into()))
    }
}

impl std::fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            SourceSpec::Scenario(name) => write!(f, "scenario:{}", name.as_str()),
            SourceSpec::Folder(dir) => write!(f, "{}", dir.display()),
            SourceSpec::Rtsp(url) => f.write_str(url),
        }
    }
}

/// Why a source could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// `scenario:NAME` with a name the renderer does not know.
    #[error("unknown scenario {0:?} (car-chaser or person-finder)")]
    UnknownScenario(String),
    /// The sequence folder could not be read.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// The scenario could not be planned.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A rendered frame could not be kept as JPEG.
    #[error("keeping a rendered frame: {0}")]
    Jpeg(#[from] JpegError),
    /// A kept frame could not be decoded.
    #[error("decoding kept frame {index}: {source}")]
    Decode {
        /// Its 0-based index.
        index: usize,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// A folder with no frames cannot be replayed.
    #[error("{0}: no frames to replay")]
    Empty(PathBuf),
    /// `--fps` must be a positive rate.
    #[error("frame rate {0}: must be positive and finite")]
    FrameRate(f64),
    /// The RTSP camera failed.
    #[error(transparent)]
    Rtsp(#[from] rtsp::RtspError),
    /// The RTSP camera ended its stream before its first frame, so the
    /// frame size is unknown.
    #[error("{0}: the camera's stream ended before its first frame")]
    NoFirstFrame(String),
}

/// Something that produces a stream of images.
pub trait FrameSource: Send {
    /// The next image, blocking until it is due; `None` when the stream has
    /// ended.
    fn next_image(&mut self) -> Result<Option<Arc<RgbImage>>, SourceError>;

    /// The frames' size (width, height).
    fn size(&self) -> (u32, u32);
}

/// Opens `spec`, replaying folders and scenarios at `fps` frames a second.
pub fn open(spec: &SourceSpec, fps: f64) -> Result<Box<dyn FrameSource>, SourceError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(SourceError::FrameRate(fps));
    }
    let period = Duration::from_secs_f64(1.0 / fps);
    let source: Box<dyn FrameSource> = match spec {
        SourceSpec::Folder(dir) => {
            let seq = Sequence::open(dir)?.with_cache(0);
            if seq.is_empty() {
                return Err(SourceError::Empty(dir.clone()));
            }
            Box::new(Replay::new(FolderFrames(seq), period))
        }
        SourceSpec::Scenario(name) => {
            let spec = ScenarioSpec::new(*name, Phase::Train, DEFAULT_SEED);
            Box::new(Replay::new(RenderedFrames::new(Scenario::new(spec)?), period))
        }
        SourceSpec::Rtsp(url) => Box::new(Camera::open(url)?),
    };
    Ok(source)
}

/// A live RTSP camera: frames come at the camera's own rate. Its size is
/// known once it plays (from the stream's parameters, else from its first
/// frame, which is then handed out first).
struct Camera {
    source: rtsp::RtspSource,
    size: (u32, u32),
    first: Option<RgbImage>,
}

impl Camera {
    fn open(url: &str) -> Result<Self, SourceError> {
        let mut source = rtsp::RtspSource::open(url)?;
        let (size, first) = match source.frame_size() {
            Some(size) => (size, None),
            None => {
                let first = source
                    .next_image()?
                    .ok_or_else(|| SourceError::NoFirstFrame(url.to_string()))?;
                (first.dimensions(), Some(first))
            }
        };
        Ok(Self { source, size, first })
    }
}

impl FrameSource for Camera {
    fn next_image(&mut self) -> Result<Option<Arc<RgbImage>>, SourceError> {
        if let Some(first) = self.first.take() {
            return Ok(Some(Arc::new(first)));
        }
        Ok(self.source.next_image()?.map(Arc::new))
    }

    fn size(&self) -> (u32, u32) {
        self.size
    }
}

/// Frames addressed by index, for replay.
trait IndexedFrames: Send {
    fn len(&self) -> usize;
    fn size(&self) -> (u32, u32);
    fn get(&mut self, index: usize) -> Result<Arc<RgbImage>, SourceError>;
}

/// A sequence folder's frames, decoded as they are needed.
struct FolderFrames(Sequence);

impl IndexedFrames for FolderFrames {
    fn len(&self) -> usize {
        self.0.len()
    }

    fn size(&self) -> (u32, u32) {
        self.0.size()
    }

    fn get(&mut self, index: usize) -> Result<Arc<RgbImage>, SourceError> {
        Ok(self.0.frame(index)?)
    }
}

/// JPEG quality the rendered frames are kept at: the quality `scenario`
/// writes its folders with, so replaying the scenario shows what a
/// rendered folder does.
const KEPT_QUALITY: u8 = 90;

/// The scenario's frames, each rendered the first time it is needed and
/// kept as JPEG (a tenth of the raw size) for the later loops.
struct RenderedFrames {
    scenario: Scenario,
    kept: Vec<Option<Vec<u8>>>,
}

impl RenderedFrames {
    fn new(scenario: Scenario) -> Self {
        let kept = vec![None; scenario.spec().frames];
        Self { scenario, kept }
    }
}

impl IndexedFrames for RenderedFrames {
    fn len(&self) -> usize {
        self.kept.len()
    }

    fn size(&self) -> (u32, u32) {
        (self.scenario.spec().width, self.scenario.spec().height)
    }

    fn get(&mut self, index: usize) -> Result<Arc<RgbImage>, SourceError> {
        if let Some(jpeg) = &self.kept[index] {
            let image = image::load_from_memory_with_format(jpeg, image::ImageFormat::Jpeg)
                .map_err(|source| SourceError::Decode { index, source })?;
            return Ok(Arc::new(image.into_rgb8()));
        }
        let image = self.scenario.render(index).image;
        let mut jpeg = Vec::new();
        encode_jpeg(&image, KEPT_QUALITY, &mut jpeg)?;
        self.kept[index] = Some(jpeg);
        Ok(Arc::new(image))
    }
}

/// Indexed frames replayed in a loop, one every `period` (later when a
/// frame takes longer to produce; the schedule then restarts from it rather
/// than bursting to catch up).
struct Replay<F> {
    frames: F,
    period: Duration,
    next: usize,
    due: Option<Instant>,
}

impl<F: IndexedFrames> Replay<F> {
    fn new(frames: F, period: Duration) -> Self {
        Self {
            frames,
            period,
            next: 0,
            due: None,
        }
    }
}

impl<F: IndexedFrames> FrameSource for Replay<F> {
    fn next_image(&mut self) -> Result<Option<Arc<RgbImage>>, SourceError> {
        let image = self.frames.get(self.next)?;
        self.next = (self.next + 1) % self.frames.len();
        if let Some(due) = self.due {
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let shown = Instant::now();
        self.due = Some(match self.due {
            // On time, or late by less than a period: keep the cadence.
            Some(due) if due + self.period > shown => due + self.period,
            _ => shown + self.period,
        });
        Ok(Some(image))
    }

    fn size(&self) -> (u32, u32) {
        self.frames.size()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_by_their_prefix() {
        assert_eq!(
            "scenario:car-chaser".parse::<SourceSpec>().unwrap(),
            SourceSpec::Scenario(ScenarioName::CarChaser)
        );
        assert!(matches!(
            "scenario:nope".parse::<SourceSpec>(),
            Err(SourceError::UnknownScenario(_))
        ));
        assert_eq!(
            "rtsp://127.0.0.1:8554/cam".parse::<SourceSpec>().unwrap(),
            SourceSpec::Rtsp("rtsp://127.0.0.1:8554/cam".into())
        );
        assert_eq!(
            "some/dir".parse::<SourceSpec>().unwrap(),
            SourceSpec::Folder("some/dir".into())
        );
        let closed = open(&SourceSpec::Rtsp("rtsp://127.0.0.1:1/x".into()), 30.0);
        assert!(matches!(closed, Err(SourceError::Rtsp(_))));
        assert!(matches!(
            open(&SourceSpec::default(), 0.0),
            Err(SourceError::FrameRate(_))
        ));
    }

    /// Numbered flat frames.
    struct Numbered(usize);

    impl IndexedFrames for Numbered {
        fn len(&self) -> usize {
            self.0
        }

        fn size(&self) -> (u32, u32) {
            (4, 4)
        }

        fn get(&mut self, index: usize) -> Result<Arc<RgbImage>, SourceError> {
            Ok(Arc::new(RgbImage::from_pixel(4, 4, image::Rgb([index as u8; 3]))))
        }
    }

    #[test]
    fn a_replay_loops_at_its_rate() {
        let period = Duration::from_millis(20);
        let mut replay = Replay::new(Numbered(3), period);
        let start = Instant::now();
        let shades: Vec<u8> = (0..7)
            .map(|_| replay.next_image().unwrap().unwrap().get_pixel(0, 0).0[0])
            .collect();
        assert_eq!(shades, [0, 1, 2, 0, 1, 2, 0]);
        // Six periods between the first frame and the seventh.
        assert!(start.elapsed() >= 6 * period, "{:?}", start.elapsed());
    }
}
