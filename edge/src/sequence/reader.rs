//! Opening a sequence folder and decoding its frames on demand.

use super::{
    parse_groundtruth, parse_lookalikes, FrameRange, Metadata, SequenceError, GROUNDTRUTH, GROUNDTRUTH_RECT,
    IMG_DIR, LOOKALIKES, METADATA,
};
use crate::geometry::BBox;
use image::RgbImage;
use std::collections::VecDeque;
use std::fs;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// How many decoded frames a sequence keeps by default: enough for a tracker
/// or trainer looking a few frames back, small next to a long sequence.
const DEFAULT_CACHE: usize = 8;

/// A validated sequence folder whose frames are decoded lazily.
///
/// Shareable across threads; [`Sequence::frame`] takes `&self`.
#[derive(Debug)]
pub struct Sequence {
    dir: PathBuf,
    frames: Vec<PathBuf>,
    /// 0-based index in the folder of `frames[0]` (not 0 after [`Sequence::select`]).
    first: usize,
    /// Whether the folder has a ground-truth file.
    labelled: bool,
    groundtruth: Vec<Option<BBox>>,
    lookalikes: Option<Vec<Vec<BBox>>>,
    width: u32,
    height: u32,
    metadata: Option<Metadata>,
    cache: Mutex<VecDeque<(usize, Arc<RgbImage>)>>,
    cache_capacity: usize,
}

impl Sequence {
    /// Opens and validates `dir` (see the [module docs](super)): every frame
    /// must exist, carry a readable header of the same size as the first and
    /// not be truncated; the ground truth must exist, parse and have one line
    /// per frame. Errors name the file and line.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, SequenceError> {
        let seq = Self::open_unlabelled(dir)?;
        if !seq.labelled {
            return Err(SequenceError::NoGroundTruth(seq.dir));
        }
        Ok(seq)
    }

    /// Opens and validates `dir` as [`Sequence::open`] does, but reads a
    /// folder without a ground-truth file too (unlabelled footage): every
    /// frame then has no target box and [`Sequence::is_labelled`] is false.
    pub fn open_unlabelled(dir: impl AsRef<Path>) -> Result<Self, SequenceError> {
        let dir = dir.as_ref().to_path_buf();
        let frames = list_frames(&dir)?;
        let gt_path = [GROUNDTRUTH, GROUNDTRUTH_RECT]
            .iter()
            .map(|name| dir.join(name))
            .find(|p| p.is_file());
        let groundtruth = match &gt_path {
            Some(gt_path) => {
                let text = fs::read_to_string(gt_path).map_err(SequenceError::io(gt_path))?;
                let groundtruth = parse_groundtruth(&text, gt_path)?;
                SequenceError::check_line_count(gt_path, groundtruth.len(), frames.len())?;
                groundtruth
            }
            None => vec![None; frames.len()],
        };
        let lookalikes_path = dir.join(LOOKALIKES);
        let lookalikes = if lookalikes_path.is_file() {
            let text = fs::read_to_string(&lookalikes_path).map_err(SequenceError::io(&lookalikes_path))?;
            let lookalikes = parse_lookalikes(&text, &lookalikes_path)?;
            SequenceError::check_line_count(&lookalikes_path, lookalikes.len(), frames.len())?;
            Some(lookalikes)
        } else {
            None
        };
        let (width, height) = frame_header(&frames[0])?;
        for path in &frames {
            let (w, h) = frame_header(path)?;
            if (w, h) != (width, height) {
                return Err(SequenceError::FrameSize {
                    path: path.clone(),
                    got_w: w,
                    got_h: h,
                    want_w: width,
                    want_h: height,
                });
            }
            check_not_truncated(path)?;
        }
        let meta_path = dir.join(METADATA);
        let metadata = if meta_path.is_file() {
            let text = fs::read_to_string(&meta_path).map_err(SequenceError::io(&meta_path))?;
            let meta = serde_json::from_str(&text).map_err(|source| SequenceError::Metadata {
                path: meta_path.clone(),
                source,
            })?;
            Some(meta)
        } else {
            None
        };
        Ok(Self {
            dir,
            frames,
            first: 0,
            labelled: gt_path.is_some(),
            groundtruth,
            lookalikes,
            width,
            height,
            metadata,
            cache: Mutex::new(VecDeque::new()),
            cache_capacity: DEFAULT_CACHE,
        })
    }

    /// The frames `range` of this sequence alone, as if the folder held
    /// nothing else; frame 0 of the result is frame `range.first` (1-based)
    /// of this one. [`Sequence::first_frame`] keeps counting in the folder.
    pub fn select(mut self, range: FrameRange) -> Result<Self, SequenceError> {
        let len = self.frames.len();
        let last = range.last.unwrap_or(len);
        if range.first < 1 || range.first > last || last > len {
            return Err(SequenceError::Frames {
                path: self.dir,
                range,
                len,
            });
        }
        let keep = range.first - 1..last;
        self.frames = self.frames.drain(keep.clone()).collect();
        self.groundtruth = self.groundtruth.drain(keep.clone()).collect();
        if let Some(lookalikes) = &mut self.lookalikes {
            *lookalikes = lookalikes.drain(keep.clone()).collect();
        }
        self.first += keep.start;
        self.cache = Mutex::new(VecDeque::new());
        Ok(self)
    }

    /// The 0-based index in the folder of this sequence's frame 0: 0, or
    /// where a [`Sequence::select`]ed range starts.
    pub fn first_frame(&self) -> usize {
        self.first
    }

    /// Whether the folder has a ground-truth file ([`Sequence::open`]
    /// requires one; [`Sequence::open_unlabelled`] does not).
    pub fn is_labelled(&self) -> bool {
        self.labelled
    }

    /// Sets how many decoded frames are kept (0 disables the cache).
    pub fn with_cache(mut self, frames: usize) -> Self {
        self.cache_capacity = frames;
        self
    }

    /// The folder this sequence was read from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when there is no frame (never, for an opened sequence).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Frame size `(width, height)` in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The ground-truth box of every frame (`None` where the target is absent).
    pub fn groundtruth(&self) -> &[Option<BBox>] {
        &self.groundtruth
    }

    /// The ground-truth box of frame `index` (0-based).
    pub fn truth(&self, index: usize) -> Option<BBox> {
        self.groundtruth.get(index).copied().flatten()
    }

    /// The boxes of the target's look-alikes in every frame, when the folder
    /// has a `lookalikes.txt` (rendered scenarios do).
    pub fn lookalikes(&self) -> Option<&[Vec<BBox>]> {
        self.lookalikes.as_deref()
    }

    /// The parsed `scenario.json`, when the folder has one.
    pub fn metadata(&self) -> Option<&Metadata> {
        self.metadata.as_ref()
    }

    /// The file of frame `index` (0-based).
    pub fn frame_path(&self, index: usize) -> Option<&Path> {
        self.frames.get(index).map(PathBuf::as_path)
    }

    /// Decodes frame `index` (0-based) as RGB, or returns it from the cache.
    pub fn frame(&self, index: usize) -> Result<Arc<RgbImage>, SequenceError> {
        let path = self.frames.get(index).ok_or_else(|| SequenceError::Index {
            path: self.dir.clone(),
            index,
            len: self.frames.len(),
        })?;
        if let Some(hit) = self.lock_cache().iter().find(|(i, _)| *i == index) {
            return Ok(hit.1.clone());
        }
        let image = image::open(path)
            .map_err(|source| SequenceError::Frame {
                path: path.clone(),
                source,
            })?
            .into_rgb8();
        let image = Arc::new(image);
        if self.cache_capacity > 0 {
            let mut cache = self.lock_cache();
            if cache.len() >= self.cache_capacity {
                cache.pop_front();
            }
            cache.push_back((index, image.clone()));
        }
        Ok(image)
    }

    fn lock_cache(&self) -> std::sync::MutexGuard<'_, VecDeque<(usize, Arc<RgbImage>)>> {
        // The cache holds no invariant a panicking reader could break.
        self.cache.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// True for the file endings a sequence folder's frames may have.
fn is_frame_file(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| ["jpg", "jpeg", "png"].contains(&e.to_ascii_lowercase().as_str()))
}

/// The frames of `dir/img` sorted by file name. When every name is a number
/// (OTB's `0001.jpg`), a gap in the numbering is a missing frame. A `dir`
/// that is itself a folder of frames (the user passed `DIR/img`) is refused
/// with its parent named.
fn list_frames(dir: &Path) -> Result<Vec<PathBuf>, SequenceError> {
    let img_dir = &dir.join(IMG_DIR);
    if !img_dir.is_dir() && holds_frames(dir) {
        let parent = dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        return Err(SequenceError::FramesFolder {
            path: dir.to_path_buf(),
            parent: parent.to_path_buf(),
        });
    }
    let mut frames = Vec::new();
    for entry in fs::read_dir(img_dir).map_err(SequenceError::io(img_dir))? {
        let path = entry.map_err(SequenceError::io(img_dir))?.path();
        if is_frame_file(&path) {
            frames.push(path);
        }
    }
    if frames.is_empty() {
        return Err(SequenceError::NoFrames(img_dir.to_path_buf()));
    }
    frames.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    let numbers: Option<Vec<u64>> = frames
        .iter()
        .map(|p| p.file_stem()?.to_str()?.parse().ok())
        .collect();
    if let Some(numbers) = numbers {
        let mut sorted = numbers.clone();
        sorted.sort_unstable();
        for pair in sorted.windows(2) {
            if pair[1] != pair[0] + 1 {
                let after = &frames[numbers.iter().position(|&n| n == pair[0]).unwrap_or(0)];
                return Err(SequenceError::Io {
                    path: after.clone(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        format!(
                            "frame numbering jumps from {} to {}: missing frame(s)",
                            pair[0], pair[1]
                        ),
                    ),
                });
            }
        }
    }
    Ok(frames)
}

/// Whether `dir` directly holds frame files.
fn holds_frames(dir: &Path) -> bool {
    fs::read_dir(dir).is_ok_and(|entries| entries.flatten().any(|e| is_frame_file(&e.path())))
}

fn frame_header(path: &Path) -> Result<(u32, u32), SequenceError> {
    image::ImageReader::open(path)
        .map_err(SequenceError::io(path))?
        .with_guessed_format()
        .map_err(SequenceError::io(path))?
        .into_dimensions()
        .map_err(|source| SequenceError::Frame {
            path: path.to_path_buf(),
            source,
        })
}

/// Refuses a frame whose file stops before its format's end marker (JPEG's
/// EOI, PNG's IEND), the usual mark of an interrupted copy. Cheaper than a
/// full decode of every frame at open time.
fn check_not_truncated(path: &Path) -> Result<(), SequenceError> {
    const TAIL: u64 = 64;
    let mut file = fs::File::open(path).map_err(SequenceError::io(path))?;
    let mut head = [0u8; 8];
    file.read_exact(&mut head).map_err(SequenceError::io(path))?;
    let len = file.metadata().map_err(SequenceError::io(path))?.len();
    file.seek(SeekFrom::Start(len.saturating_sub(TAIL)))
        .map_err(SequenceError::io(path))?;
    let mut tail = Vec::with_capacity(TAIL as usize);
    file.read_to_end(&mut tail).map_err(SequenceError::io(path))?;
    let has = |marker: &[u8]| tail.windows(marker.len()).any(|w| w == marker);
    let complete = if head.starts_with(&[0xFF, 0xD8]) {
        has(&[0xFF, 0xD9])
    } else if head.starts_with(b"\x89PNG") {
        has(b"IEND")
    } else {
        true
    };
    if complete {
        Ok(())
    } else {
        Err(SequenceError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                "truncated frame (no end marker)",
            ),
        })
    }
}
