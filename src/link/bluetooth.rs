//! The bluetooth link (placeholder).

use super::{Link, LinkError, OpenOptions};

/// Open the bluetooth link (placeholder).
pub fn open(_path: &std::path::Path, _opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    Err(LinkError::NotFound(
        "the bluetooth link is not implemented yet".into(),
    ))
}
