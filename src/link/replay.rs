//! The replay link (placeholder).

use super::{Link, LinkError, OpenOptions};

/// Open the replay link (placeholder).
pub fn open(_file: &std::path::Path, _opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    Err(LinkError::NotFound(
        "the replay link is not implemented yet".into(),
    ))
}
