//! The detections CSV: what `clickbait-edge detect` writes and
//! `clickbait-edge ap` reads.
//!
//! ```text
//! frame,score,x,y,w,h
//! 1,0.93,101.5,40,32.25,18
//! 3,0.41,12,300,8,9
//! ```
//!
//! One detection per line; `frame` is the 1-based index of the frame in its
//! sequence folder, `x,y,w,h` the box in the frame's pixels (as in
//! `groundtruth.txt`). The header line is written first and optional when
//! reading. Spaces around fields are allowed; any other deviation (wrong
//! field count, a non-number, a frame outside the folder, a negative size, a
//! non-finite value, an empty line before the end) is refused with the file
//! and line.

use crate::geometry::BBox;
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The header line of a detections CSV.
pub const DETECTIONS_HEADER: &str = "frame,score,x,y,w,h";

/// One detected box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// 0-based index of the frame in its sequence folder (the CSV's `frame`
    /// column is `index + 1`).
    pub index: usize,
    /// Detector confidence; higher is more confident.
    pub score: f64,
    /// The box, in the frame's pixels.
    pub bbox: BBox,
}

/// Why a detections CSV could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DetectionsError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The CSV file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A line is malformed.
    #[error("{path}:{line}: {message}")]
    Line {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
}

/// Reads the detections CSV at `path` for a sequence of `frames` frames.
pub fn read_detections(path: &Path, frames: usize) -> Result<Vec<Detection>, DetectionsError> {
    let text = fs::read_to_string(path).map_err(|source| DetectionsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_detections(&text, path, frames)
}

/// Parses the text of a detections CSV (see the [module docs](self)) for a
/// sequence of `frames` frames. `path` only names the file in errors.
pub fn parse_detections(text: &str, path: &Path, frames: usize) -> Result<Vec<Detection>, DetectionsError> {
    text.trim_end()
        .lines()
        .enumerate()
        .filter(|&(i, line)| !(i == 0 && line.trim() == DETECTIONS_HEADER))
        .map(|(i, line)| {
            parse_line(line, frames).map_err(|message| DetectionsError::Line {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            })
        })
        .collect()
}

fn parse_line(line: &str, frames: usize) -> Result<Detection, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 6 {
        return Err(format!(
            "expected 6 fields {DETECTIONS_HEADER}, found {} in {line:?}",
            fields.len()
        ));
    }
    let frame: usize = fields[0]
        .parse()
        .map_err(|_| format!("frame {:?} is not a positive integer", fields[0]))?;
    if !(1..=frames).contains(&frame) {
        return Err(format!(
            "frame {frame} is outside the sequence's frames 1..={frames}"
        ));
    }
    let mut v = [0.0f64; 5];
    for (slot, field) in v.iter_mut().zip(&fields[1..]) {
        *slot = field
            .parse()
            .map_err(|_| format!("field {field:?} is not a number"))?;
        if !slot.is_finite() {
            return Err(format!("field {field:?} is not finite"));
        }
    }
    let [score, x, y, w, h] = v;
    if w < 0.0 || h < 0.0 {
        return Err(format!("negative size {w}x{h}"));
    }
    Ok(Detection {
        index: frame - 1,
        score,
        bbox: BBox::new(x, y, w, h),
    })
}

/// Writes `detections` to `path` as a detections CSV, header first. Numbers
/// are written in Rust's shortest round-trip form, so reading the file back
/// gives exactly the same values.
pub fn write_detections(path: &Path, detections: &[Detection]) -> Result<(), DetectionsError> {
    let io_error = |source| DetectionsError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut out = BufWriter::new(fs::File::create(path).map_err(io_error)?);
    writeln!(out, "{DETECTIONS_HEADER}").map_err(io_error)?;
    for d in detections {
        let b = d.bbox;
        writeln!(out, "{},{},{},{},{},{}", d.index + 1, d.score, b.x, b.y, b.w, b.h).map_err(io_error)?;
    }
    out.flush().map_err(io_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Detection>, DetectionsError> {
        parse_detections(text, Path::new("dets.csv"), 5)
    }

    fn error_of(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    #[test]
    fn reads_with_or_without_header() {
        let expected = vec![
            Detection {
                index: 0,
                score: 0.9,
                bbox: BBox::new(1.0, 2.0, 3.0, 4.0),
            },
            Detection {
                index: 4,
                score: -1.5,
                bbox: BBox::new(-2.0, 0.5, 0.0, 7.25),
            },
        ];
        let body = "1,0.9,1,2,3,4\n5, -1.5 ,-2,0.5,0,7.25\n";
        assert_eq!(parse(body).unwrap(), expected);
        assert_eq!(
            parse(&format!("{DETECTIONS_HEADER}\n{body}\n\n")).unwrap(),
            expected
        );
        assert_eq!(parse("").unwrap(), vec![]);
        assert_eq!(parse(DETECTIONS_HEADER).unwrap(), vec![]);
    }

    #[test]
    fn refuses_bad_lines_naming_file_and_line() {
        assert!(error_of("1,0.9,1,2,3").starts_with("dets.csv:1: expected 6 fields"));
        assert!(error_of("frame,score,x,y,w,h\n1,0.9,1,2,3,4\n2,x,1,2,3,4")
            .starts_with("dets.csv:3: field \"x\""));
        assert!(error_of("1,0.9,1,2,3,4\n\n1,0.9,1,2,3,4").starts_with("dets.csv:2: expected 6 fields"));
        assert!(error_of("0,0.9,1,2,3,4").contains("frame 0 is outside the sequence's frames 1..=5"));
        assert!(error_of("6,0.9,1,2,3,4").contains("frame 6 is outside"));
        assert!(error_of("1.5,0.9,1,2,3,4").contains("frame \"1.5\" is not a positive integer"));
        assert!(error_of("1,0.9,1,2,-3,4").starts_with("dets.csv:1: negative size"));
        assert!(error_of("1,NaN,1,2,3,4").contains("field \"NaN\" is not finite"));
        assert!(error_of("1,inf,1,2,3,4").contains("not finite"));
        assert!(error_of("1,0.5,1,NaN,3,4").contains("not finite"));
        // The header is only a header on the first line.
        assert!(error_of("1,0.9,1,2,3,4\nframe,score,x,y,w,h").starts_with("dets.csv:2: frame \"frame\""));
    }

    #[test]
    fn write_then_read_gives_the_same_detections() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dets.csv");
        let detections = vec![
            Detection {
                index: 2,
                score: 0.1 + 0.2,
                bbox: BBox::new(1.0 / 3.0, 2e-9, 30.0, 1e7),
            },
            Detection {
                index: 0,
                score: 1.0,
                bbox: BBox::new(0.0, 0.0, 1.0, 1.0),
            },
        ];
        write_detections(&path, &detections).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("frame,score,x,y,w,h\n3,"));
        assert_eq!(read_detections(&path, 3).unwrap(), detections);
        let missing = read_detections(&dir.path().join("none.csv"), 3).unwrap_err();
        assert!(missing.to_string().contains("none.csv"));
    }
}
