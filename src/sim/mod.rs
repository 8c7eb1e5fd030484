//! The virtual brick: a firmware emulation that answers direct-command telegrams like the LEGO
//! firmware ([`firmware`]), wired to a small 2D world ([`world`]), reachable in-process as a
//! link or over a pseudo-terminal ([`pty`]), with a latency and fault model ([`link_model`]).
//! Time is always passed in; nothing here sleeps or reads a clock.

pub mod firmware;
pub mod link_model;
// Pseudo-terminals are a Unix facility; on Windows `virtual-brick --pty` says so and exits 2.
#[cfg(unix)]
pub mod pty;
pub mod render;
#[cfg(unix)]
pub mod usb_bus;
pub mod world;

pub use firmware::VirtualBrick;
