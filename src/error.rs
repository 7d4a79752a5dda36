//! The one error type of the crate: every fallible function returns [`Result`]. The checks
//! that make its `Value` errors are in [`crate::validate`]; allocation in [`crate::alloc`].

use std::fmt;

/// Everything that can go wrong in quadrs. No variant knows about Python; the bindings map
/// [`Error::Value`] to `ValueError`, [`Error::Memory`] to `MemoryError`, and so on.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// An argument has a wrong value or shape. `arg` names the argument as the user wrote it.
    Value {
        /// The argument's name.
        arg: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A result would not fit in memory (or its size overflows `usize`).
    Memory {
        /// What was to be allocated.
        what: String,
        /// The number of bytes asked for, when it could be computed.
        bytes: Option<u128>,
    },
    /// A numerical procedure failed (for example a singular matrix).
    Numerical(String),
    /// The work was cancelled (Ctrl-C between chunks).
    Interrupted,
}

impl Error {
    /// Shorthand for [`Error::Value`].
    pub fn value(arg: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Value {
            arg: arg.into(),
            msg: msg.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Value { arg, msg } => write!(f, "{arg}: {msg}"),
            Error::Memory {
                what,
                bytes: Some(b),
            } => {
                write!(
                    f,
                    "{what}: cannot allocate {b} bytes ({:.3e} GiB)",
                    *b as f64 / 1073741824.0
                )
            }
            Error::Memory { what, bytes: None } => {
                write!(f, "{what}: size overflows the address space")
            }
            Error::Numerical(msg) => write!(f, "{msg}"),
            Error::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for Error {}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
