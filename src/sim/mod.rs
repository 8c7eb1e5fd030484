//! The virtual brick as the rest of nxt-learn meets it. The brick itself (firmware emulation,
//! 2D world, link model) is the pure crate [`nxt_sim`], re-exported here; this module adds what
//! needs the machine: serving it on a pseudo-terminal ([`pty`]) or an emulated USB bus
//! ([`usb_bus`]) in real time, and drawing an arena and a trajectory to SVG ([`render`]).

pub use nxt_sim::{firmware, link_model, world, VirtualBrick};
// Pseudo-terminals are a Unix facility; on Windows `virtual-brick --pty` says so and exits 2.
#[cfg(unix)]
pub mod pty;
pub mod render;
#[cfg(unix)]
pub mod usb_bus;
