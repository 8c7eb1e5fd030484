//! The virtual NXT brick, without I/O: a firmware emulation that answers direct-command
//! telegrams as the LEGO firmware does ([`firmware`]), wired to a small 2D world with the robot
//! in it ([`world`], described by [`robot`]), and a latency and fault model of USB and
//! Bluetooth ([`link_model`]). Time is always passed in: nothing here sleeps or reads a clock,
//! and the only file it reads is a world or robot config asked for by name.
//!
//! The servers that put it on a pseudo-terminal or an emulated USB bus, in real time, are in
//! the nxt-learn crate (`nxt_learn::sim`).

pub mod firmware;
pub mod link_model;
pub mod robot;
pub mod world;

pub use firmware::VirtualBrick;
