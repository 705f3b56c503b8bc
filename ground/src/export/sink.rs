//! Where an export's files go: a folder or a zip in memory.

use super::ExportError;
use std::io::{Cursor, Write};
use std::path::{Path, PathBuf};
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipWriter};

/// Takes an export's files, by path relative to the data set's root
/// (`/`-separated).
pub trait Sink {
    /// Writes the file `path` with `bytes`.
    fn put(&mut self, path: &str, bytes: &[u8]) -> Result<(), ExportError>;
}

/// Files in a folder.
pub struct DirSink {
    root: PathBuf,
}

impl DirSink {
    /// A sink into `root`, created if needed; refused unless it is empty,
    /// so an export never mixes with an older one's files.
    pub fn new(root: &Path) -> Result<Self, ExportError> {
        let write_error = |source| ExportError::Write {
            path: root.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(root).map_err(write_error)?;
        if std::fs::read_dir(root).map_err(write_error)?.next().is_some() {
            return Err(ExportError::NotEmpty(root.to_path_buf()));
        }
        Ok(Self {
            root: root.to_path_buf(),
        })
    }
}

impl Sink for DirSink {
    fn put(&mut self, path: &str, bytes: &[u8]) -> Result<(), ExportError> {
        let path = self.root.join(path);
        let write_error = |source| ExportError::Write {
            path: path.clone(),
            source,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(write_error)?;
        }
        std::fs::write(&path, bytes).map_err(write_error)
    }
}

/// Files in a zip archive in memory.
pub struct ZipSink {
    zip: ZipWriter<Cursor<Vec<u8>>>,
}

impl Default for ZipSink {
    fn default() -> Self {
        Self::new()
    }
}

impl ZipSink {
    /// An empty archive.
    pub fn new() -> Self {
        Self {
            zip: ZipWriter::new(Cursor::new(Vec::new())),
        }
    }

    /// The archive's bytes.
    pub fn finish(self) -> Result<Vec<u8>, ExportError> {
        Ok(self.zip.finish()?.into_inner())
    }
}

impl Sink for ZipSink {
    fn put(&mut self, path: &str, bytes: &[u8]) -> Result<(), ExportError> {
        // JPEG is compressed already: deflating it again costs time for
        // nothing.
        let method = if path.ends_with(".jpg") {
            CompressionMethod::Stored
        } else {
            CompressionMethod::Deflated
        };
        self.zip
            .start_file(path, SimpleFileOptions::default().compression_method(method))?;
        self.zip.write_all(bytes).map_err(|source| ExportError::Write {
            path: PathBuf::from(path),
            source,
        })
    }
}
