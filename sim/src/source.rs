//! Errors for files a user hands us (catalogs, scenarios): file, line, field, expectation.

use std::path::Path;

/// A problem with a user's file, saying where it is and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file (or directory) could not be read.
    #[error("cannot read {file}: {source}")]
    Io {
        /// Path of the file, as displayed.
        file: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The text is not valid TOML, or its tables or fields do not fit the format.
    #[error("{file}:{line}: {message}")]
    Syntax {
        /// Name of the file (its path, or the origin given to the parser).
        file: String,
        /// 1-based line of the problem.
        line: usize,
        /// The TOML parser's message.
        message: String,
    },
    /// A field parsed but holds a value that is not allowed.
    #[error("{file}:{line}: field `{field}`: expected {expected}")]
    Invalid {
        /// Name of the file (its path, or the origin given to the parser).
        file: String,
        /// 1-based line of the offending value.
        line: usize,
        /// Name of the offending field, e.g. `size`.
        field: String,
        /// What the field should hold, in words (often with what was found).
        expected: String,
    },
}

impl SourceError {
    /// The [`SourceError::Io`] for failing to read `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        SourceError::Io { file: path.display().to_string(), source }
    }

    /// A [`SourceError::Syntax`] from a TOML parse error, located by its span in `text`.
    pub fn toml(file: &str, text: &str, e: &toml::de::Error) -> Self {
        let line = e.span().map(|s| line_of(text, s.start)).unwrap_or(1);
        SourceError::Syntax { file: file.to_string(), line, message: e.message().trim().to_string() }
    }
}

/// 1-based line of a byte offset.
pub fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}
