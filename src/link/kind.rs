//! [`LinkKind`], the transport a link is: a leaf, so the trace format can name the kind a run
//! was recorded on without depending on the link layer.

/// What kind of transport a link is; decides READ IO MAP clamps and pipelining defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkKind {
    /// USB bulk transfers, 64-byte packets, no length prefix.
    Usb,
    /// Bluetooth SPP / serial device file with the 2-byte length prefix.
    Bluetooth,
    /// The in-process virtual brick.
    Sim,
    /// A recorded trace played back.
    Replay,
}

impl LinkKind {
    /// Largest READ IO MAP payload the brick returns on this transport (55 on USB, 119 on BT).
    pub fn max_iomap_read(self) -> u16 {
        match self {
            LinkKind::Usb => 55,
            _ => 119,
        }
    }
}
