//! Firmware emulation (placeholder, see issue 3).

/// The virtual brick (placeholder).
#[derive(Debug)]
pub struct VirtualBrick;
