//! MCAP recordings: ros2msg message types, CDR, writer, reader and dataset builder.

pub mod cdr;
pub mod error;
pub mod msg;

pub use error::{CdrError, RecordingError, Result};
pub use msg::*;
