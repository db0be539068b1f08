//! The one error type of the core. The binding maps each variant to a Python exception.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The mesh is malformed (lengths, indices, cell types) or empty.
    Mesh(String),
    /// A scalar field is missing values or holds NaN/Inf.
    Field(String),
    /// An option is out of its domain (particle size, unit distance, image size, ...).
    Invalid(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Mesh(m) | Error::Field(m) | Error::Invalid(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for Error {}
