//! The six motor fields that SETOUTPUTSTATE sets and GETOUTPUTSTATE reports back, in the
//! order both telegrams carry them after the port byte.

use crate::enums::{OutputMode, RegulationMode, RunState};
use crate::wire::{put_u32, Reader};

/// What an output is told to do: the block after the port byte in SETOUTPUTSTATE and in the
/// GETOUTPUTSTATE reply (power, mode, regulation, turn ratio, run state, then the tacho limit
/// as u32 LE; 9 bytes).
///
/// Decoders accept every byte; only the SETOUTPUTSTATE encoder checks the ranges below.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct OutputSettings {
    /// Power −100..=100 (checked by the encoder); the reply reports the commanded power.
    pub power: i8,
    /// Mode bits.
    pub mode: OutputMode,
    /// Regulation mode.
    pub regulation: RegulationMode,
    /// Turn ratio −100..=100 (checked by the encoder).
    pub turn_ratio: i8,
    /// Run state; the reply reports the driver's real one.
    pub run_state: RunState,
    /// Degrees to run, 0 = forever.
    pub tacho_limit: u32,
}

impl OutputSettings {
    /// Appends the 9-byte block.
    pub(crate) fn put(&self, buf: &mut Vec<u8>) {
        buf.extend_from_slice(&[
            self.power as u8,
            self.mode.0,
            self.regulation.0,
            self.turn_ratio as u8,
            self.run_state.0,
        ]);
        put_u32(buf, self.tacho_limit);
    }

    /// Reads the 9-byte block; `None` when the telegram ends inside it.
    pub(crate) fn read(r: &mut Reader<'_>) -> Option<Self> {
        Some(OutputSettings {
            power: r.i8()?,
            mode: OutputMode(r.u8()?),
            regulation: RegulationMode(r.u8()?),
            turn_ratio: r.i8()?,
            run_state: RunState(r.u8()?),
            tacho_limit: r.u32()?,
        })
    }
}
