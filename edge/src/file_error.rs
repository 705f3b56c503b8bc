//! The one error type of the library's own files (weights, checkpoints,
//! datasets), the temporary name they are written under before the rename
//! that makes a write atomic, and the mode they end up with.

use std::path::{Path, PathBuf};

/// Why a file could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not what it should be: wrong format, damaged, or made for
    /// another network.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A tensor operation on the file's contents failed.
    #[error("{path}: {source}")]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: candle_core::Error,
    },
}

impl FileError {
    /// Maps an I/O error on `path` (for `map_err`).
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// Maps a tensor error on `path`'s contents (for `map_err`).
    pub fn tensor(path: &Path) -> impl FnOnce(candle_core::Error) -> Self + '_ {
        move |source| Self::Tensor {
            path: path.to_path_buf(),
            source,
        }
    }

    /// `path` is not what it should be, for the reason `message`.
    pub fn invalid(path: &Path, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// The name `path` is written under before being renamed into place: in the
/// same folder (so the rename is atomic) and unique to this process.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Gives `path` the mode of an ordinary file (0644: readable by everyone).
/// safetensors writes through a private temporary file (mode 0600), which
/// would leave shipped or shared weights unreadable to other users.
pub fn readable_by_all(path: &Path) -> Result<(), FileError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644))
            .map_err(FileError::io(path))?;
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}
