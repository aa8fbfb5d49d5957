//! Errors of [`super::Stack::load`]: every one names the file, the 1-based line and
//! column, and (for semantic errors) the task, input or section concerned.

use std::path::PathBuf;

pub use priostack_location::Location;

/// Why a stack file was refused.
#[derive(thiserror::Error, Debug)]
pub enum ConfigError {
    /// The stack file itself could not be read.
    #[error("{}: cannot read stack file: {source}", path.display())]
    Io {
        /// The path as given.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{loc}: TOML syntax error: {message}")]
    Syntax {
        /// Where the parser stopped.
        loc: Location,
        /// The parser's message.
        message: String,
    },
    /// The file is valid TOML but not a valid stack: unknown key, wrong type,
    /// bad value, missing file, undeclared input, ...
    #[error("{loc}: {context}: {message}")]
    Invalid {
        /// The offending value (or the table that lacks a key).
        loc: Location,
        /// What it belongs to: "task `avoid`", "input `tof`", "[robot]", ...
        context: String,
        /// What is wrong, with the expected form.
        message: String,
    },
}

impl ConfigError {
    /// Where in the file the error is, if it is about the file's content.
    pub fn location(&self) -> Option<&Location> {
        match self {
            ConfigError::Io { .. } => None,
            ConfigError::Syntax { loc, .. } | ConfigError::Invalid { loc, .. } => Some(loc),
        }
    }
}
