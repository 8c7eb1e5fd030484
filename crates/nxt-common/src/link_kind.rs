//! [`LinkKind`], the transport a link is: in the shared vocabulary, so the trace format can
//! name the kind a run was recorded on without depending on the link layer.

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

    /// How much one telegram's trip to the brick may differ from the next one's: USB's 1 ms
    /// frames, Bluetooth's 10–20 ms request delays (protocol reference Part II §7). Sim and
    /// replay links know their own (nxt-learn's `Link::request_jitter`); this is
    /// Bluetooth's, the worst case.
    pub fn request_jitter(self) -> std::time::Duration {
        match self {
            LinkKind::Usb => std::time::Duration::from_millis(1),
            _ => std::time::Duration::from_millis(10),
        }
    }
}
