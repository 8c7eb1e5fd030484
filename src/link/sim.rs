//! The sim link (placeholder).

use super::{Link, LinkError, OpenOptions};

/// Open the sim link (placeholder).
pub fn open(_world: Option<&str>, _opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    Err(LinkError::NotFound(
        "the sim link is not implemented yet".into(),
    ))
}
