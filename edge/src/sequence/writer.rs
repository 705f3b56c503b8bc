//! Writing a sequence folder.

use super::{
    format_groundtruth_line, format_lookalikes_line, Metadata, SequenceError, GROUNDTRUTH, IMG_DIR,
    LOOKALIKES, METADATA,
};
use crate::geometry::BBox;
use image::RgbImage;
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes a sequence folder frame by frame. Frames may be written from
/// several threads at once ([`SequenceWriter::write_frame`] takes `&self`);
/// [`SequenceWriter::finish`] writes the ground truth and metadata last, so a
/// folder interrupted mid-way has no ground truth and is refused on reading.
#[derive(Debug)]
pub struct SequenceWriter {
    dir: PathBuf,
    frames: usize,
    jpeg_quality: u8,
}

impl SequenceWriter {
    /// Prepares `dir` for a sequence of `frames` frames, creating `dir/img/`.
    /// An earlier sequence in `dir` (its frames, ground truth and metadata) is
    /// replaced; other files are left alone.
    pub fn create(dir: impl AsRef<Path>, frames: usize) -> Result<Self, SequenceError> {
        let dir = dir.as_ref().to_path_buf();
        let img = dir.join(IMG_DIR);
        fs::create_dir_all(&img).map_err(SequenceError::io(&img))?;
        for entry in fs::read_dir(&img).map_err(SequenceError::io(&img))? {
            let path = entry.map_err(SequenceError::io(&img))?.path();
            if path.extension().is_some_and(|e| e == "jpg" || e == "png") {
                fs::remove_file(&path).map_err(SequenceError::io(&path))?;
            }
        }
        for name in [GROUNDTRUTH, METADATA, LOOKALIKES] {
            let path = dir.join(name);
            if path.exists() {
                fs::remove_file(&path).map_err(SequenceError::io(&path))?;
            }
        }
        Ok(Self {
            dir,
            frames,
            jpeg_quality: 85,
        })
    }

    /// Sets the JPEG quality of the frames (1-100, default 85).
    pub fn with_jpeg_quality(mut self, quality: u8) -> Self {
        self.jpeg_quality = quality.clamp(1, 100);
        self
    }

    /// The file frame `index` (0-based) is written to: `img/000001.jpg` for
    /// index 0, so that name order is time order.
    pub fn frame_path(&self, index: usize) -> PathBuf {
        self.dir.join(IMG_DIR).join(format!("{:06}.jpg", index + 1))
    }

    /// Encodes and writes frame `index` (0-based) as JPEG ([`encode_jpeg`]).
    pub fn write_frame(&self, index: usize, frame: &RgbImage) -> Result<(), SequenceError> {
        let path = self.frame_path(index);
        let file = fs::File::create(&path).map_err(SequenceError::io(&path))?;
        let mut out = BufWriter::new(file);
        encode_jpeg(frame, self.jpeg_quality, &mut out).map_err(|e| match e {
            JpegError::TooLarge { width, height } => SequenceError::TooLarge {
                path: path.clone(),
                width,
                height,
            },
            JpegError::Encode(source) => SequenceError::Encode {
                path: path.clone(),
                source,
            },
        })?;
        out.flush().map_err(SequenceError::io(&path))
    }

    /// Writes the look-alikes' boxes (one line per frame), atomically.
    pub fn write_lookalikes(&self, lookalikes: &[Vec<BBox>]) -> Result<(), SequenceError> {
        let path = self.dir.join(LOOKALIKES);
        SequenceError::check_line_count(&path, lookalikes.len(), self.frames)?;
        let text: String = lookalikes
            .iter()
            .map(|boxes| format_lookalikes_line(boxes) + "\n")
            .collect();
        write_atomically(&path, text.as_bytes())
    }

    /// Writes the ground truth (one line per frame) and, when given, the
    /// metadata, each atomically (temporary file, then rename).
    pub fn finish(
        self,
        groundtruth: &[Option<BBox>],
        metadata: Option<&Metadata>,
    ) -> Result<PathBuf, SequenceError> {
        let gt_path = self.dir.join(GROUNDTRUTH);
        SequenceError::check_line_count(&gt_path, groundtruth.len(), self.frames)?;
        for index in 0..self.frames {
            let path = self.frame_path(index);
            if !path.is_file() {
                return Err(SequenceError::Io {
                    path,
                    source: std::io::Error::new(std::io::ErrorKind::NotFound, "frame was never written"),
                });
            }
        }
        let mut text = String::with_capacity(groundtruth.len() * 28);
        for b in groundtruth {
            text.push_str(&format_groundtruth_line(b.as_ref()));
            text.push('\n');
        }
        write_atomically(&gt_path, text.as_bytes())?;
        if let Some(meta) = metadata {
            let json = serde_json::to_string_pretty(meta).map_err(|source| SequenceError::Metadata {
                path: self.dir.join(METADATA),
                source,
            })?;
            write_atomically(&self.dir.join(METADATA), json.as_bytes())?;
        }
        Ok(self.dir)
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a
/// rename, so readers never see half a file.
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), SequenceError> {
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes).map_err(SequenceError::io(&tmp))?;
    fs::rename(&tmp, path).map_err(SequenceError::io(path))
}

/// Why a frame could not be encoded as JPEG.
#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    /// JPEG's sides are at most 65535 pixels.
    #[error("a {width}x{height} frame is too large for JPEG")]
    TooLarge {
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// The encoder failed.
    #[error(transparent)]
    Encode(#[from] jpeg_encoder::EncodingError),
}

/// Encodes `frame` as JPEG of `quality` (1-100) into `out`, chroma
/// subsampled 4:2:0 as video is (`jpeg-encoder`: about 3x faster than the
/// `image` crate's encoder, which was an eighth of a scenario's render time).
pub fn encode_jpeg(frame: &RgbImage, quality: u8, out: impl Write) -> Result<(), JpegError> {
    let (width, height) = frame.dimensions();
    let (Ok(w16), Ok(h16)) = (u16::try_from(width), u16::try_from(height)) else {
        return Err(JpegError::TooLarge { width, height });
    };
    let mut encoder = jpeg_encoder::Encoder::new(out, quality);
    encoder.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
    encoder.encode(frame.as_raw(), w16, h16, jpeg_encoder::ColorType::Rgb)?;
    Ok(())
}
