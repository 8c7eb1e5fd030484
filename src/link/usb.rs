//! The usb link (placeholder).

use super::{Link, LinkError, OpenOptions};

/// Open the usb link (placeholder).
pub fn open(_serial: Option<&str>, _opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    Err(LinkError::NotFound(
        "the usb link is not implemented yet".into(),
    ))
}
