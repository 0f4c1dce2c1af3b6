//! Why a run's or a sweep's files could not be written: the one error of the analysis's
//! outputs (time series, figures, sweep grids).

use std::path::PathBuf;

/// Why an output was not written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The output directory could not be made.
    #[error("cannot create {}: {source}", path.display())]
    Directory {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file could not be written (the file system, the CSV or PNG encoder).
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A figure could not be drawn (the plotting library's words).
    #[error("{0}")]
    Draw(String),
    /// No TrueType font for the figures' text.
    #[error(
        "no TrueType font for the plots: set RCM_FONT to a .ttf file or install one \
         (Debian: apt-get install fonts-dejavu-core); tried {tried}"
    )]
    NoFont {
        /// The files looked for.
        tried: String,
    },
}

impl WriteError {
    /// A file error, boxed.
    pub fn file(path: impl Into<PathBuf>, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::File { path: path.into(), source: Box::new(source) }
    }

    /// A drawing error.
    pub fn draw(e: impl std::fmt::Display) -> Self {
        Self::Draw(e.to_string())
    }
}
