//! Where the observation's values sit in the brick's IO maps, for any port assignment: which
//! READ IO MAP requests to send and how to pick the fields out of their replies.
//!
//! Why IO maps: one READ IO MAP of the Output module gives both wheels' TachoCount and one of
//! the Input module gives both bumpers' SensorBoolean and InvalidData (reference Part II §2.5),
//! where GETOUTPUTSTATE/GETINPUTVALUES would take one round trip per port. When two ports lie
//! too far apart for one read on this transport (55 bytes on USB, 119 on Bluetooth) the plan
//! falls back to one read per port. Pure: no I/O. Key type: [`ObservationPlan`].

/// Module ID of the Output module.
pub(crate) const OUTPUT_MODULE: u32 = 0x0002_0001;
/// Module ID of the Input module.
pub(crate) const INPUT_MODULE: u32 = 0x0003_0001;
/// Output module IO map: 3 × 32-byte motor structs.
pub(crate) const OUTPUT_STRIDE: u16 = 32;
/// Offset of TachoCnt (s32) in a motor struct: the count the tacho limit works against.
pub(crate) const OUTPUT_TACHO_COUNT: u16 = 0;
/// Input module IO map: 4 × 20-byte sensor structs.
pub(crate) const INPUT_STRIDE: u16 = 20;
/// Offset of SensorBoolean (u8) in a sensor struct.
pub(crate) const INPUT_SENSOR_BOOLEAN: u16 = 10;
/// Offset of InvalidData (u8, bit 0) in a sensor struct.
pub(crate) const INPUT_INVALID_DATA: u16 = 16;

/// Which IO map module a read targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Module {
    /// The Output module (motors).
    Output,
    /// The Input module (sensors).
    Input,
}

/// One READ IO MAP request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct IoRead {
    /// The module.
    pub module: Module,
    /// First byte.
    pub offset: u16,
    /// Number of bytes.
    pub len: u16,
}

impl IoRead {
    /// True when the absolute range `[at, at + n)` lies inside this read.
    fn covers(&self, at: u16, n: u16) -> bool {
        at >= self.offset && at + n <= self.offset + self.len
    }
}

/// The reads of one batched observation and where each field is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ObservationPlan {
    /// The reads, outputs first.
    pub reads: Vec<IoRead>,
    left_wheel: u8,
    right_wheel: u8,
    left_bumper: u8,
    right_bumper: u8,
}

/// The values picked out of the replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Picked {
    /// Left bumper pressed.
    pub left_bumper: bool,
    /// Right bumper pressed.
    pub right_bumper: bool,
    /// A bumper's data was still marked invalid (just after SETINPUTMODE).
    pub bumper_invalid: bool,
    /// Left wheel TachoCount.
    pub left_tacho: i32,
    /// Right wheel TachoCount.
    pub right_tacho: i32,
}

/// Why replies did not fit the plan (a reply shorter than asked for).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("io map read at offset {offset} returned {got} bytes, expected {expected}")]
pub struct PlanError {
    /// The read's offset.
    pub offset: u16,
    /// Bytes asked for.
    pub expected: u16,
    /// Bytes received.
    pub got: usize,
}

/// One read spanning the given absolute ranges `(start, len)` if it fits `max`, else one read
/// per range.
fn reads_for(module: Module, ranges: &[(u16, u16)], max: u16) -> Vec<IoRead> {
    let lo = ranges.iter().map(|r| r.0).min().unwrap_or(0);
    let hi = ranges.iter().map(|r| r.0 + r.1).max().unwrap_or(0);
    if hi - lo <= max {
        return vec![IoRead {
            module,
            offset: lo,
            len: hi - lo,
        }];
    }
    ranges
        .iter()
        .map(|&(offset, len)| IoRead {
            module,
            offset,
            len,
        })
        .collect()
}

impl ObservationPlan {
    /// The plan for these ports (0-based: wheels 0–2, bumpers 0–3) on a transport whose READ IO
    /// MAP returns at most `max_read` bytes.
    pub(crate) fn new(
        left_wheel: u8,
        right_wheel: u8,
        left_bumper: u8,
        right_bumper: u8,
        max_read: u16,
    ) -> Self {
        let tacho = |w: u8| (w as u16 * OUTPUT_STRIDE + OUTPUT_TACHO_COUNT, 4);
        let bumper = |b: u8| {
            (
                b as u16 * INPUT_STRIDE + INPUT_SENSOR_BOOLEAN,
                INPUT_INVALID_DATA - INPUT_SENSOR_BOOLEAN + 1,
            )
        };
        let mut reads = reads_for(
            Module::Output,
            &[tacho(left_wheel), tacho(right_wheel)],
            max_read,
        );
        reads.extend(reads_for(
            Module::Input,
            &[bumper(left_bumper), bumper(right_bumper)],
            max_read,
        ));
        Self {
            reads,
            left_wheel,
            right_wheel,
            left_bumper,
            right_bumper,
        }
    }

    /// When some read came back shorter than asked (the link clamps READ IO MAP), the length
    /// it was clamped to; `None` when every read is complete.
    pub(crate) fn clamped_to(&self, data: &[Vec<u8>]) -> Option<u16> {
        self.reads
            .iter()
            .zip(data)
            .filter(|(r, d)| d.len() < r.len as usize)
            .map(|(_, d)| d.len() as u16)
            .min()
            .map(|n| n.max(4))
    }

    /// Pick the values out of the replies' data, given in the order of [`Self::reads`].
    pub(crate) fn pick(&self, data: &[Vec<u8>]) -> Result<Picked, PlanError> {
        for (read, d) in self.reads.iter().zip(data) {
            if d.len() < read.len as usize {
                return Err(PlanError {
                    offset: read.offset,
                    expected: read.len,
                    got: d.len(),
                });
            }
        }
        let byte = |module: Module, at: u16| -> u8 {
            self.reads
                .iter()
                .zip(data)
                .find(|(r, _)| r.module == module && r.covers(at, 1))
                .map(|(r, d)| d[(at - r.offset) as usize])
                .unwrap_or(0)
        };
        let s32 = |at: u16| {
            i32::from_le_bytes([
                byte(Module::Output, at),
                byte(Module::Output, at + 1),
                byte(Module::Output, at + 2),
                byte(Module::Output, at + 3),
            ])
        };
        let tacho = |w: u8| s32(w as u16 * OUTPUT_STRIDE + OUTPUT_TACHO_COUNT);
        let pressed = |b: u8| {
            byte(
                Module::Input,
                b as u16 * INPUT_STRIDE + INPUT_SENSOR_BOOLEAN,
            ) != 0
        };
        let invalid =
            |b: u8| byte(Module::Input, b as u16 * INPUT_STRIDE + INPUT_INVALID_DATA) & 1 != 0;
        Ok(Picked {
            left_bumper: pressed(self.left_bumper),
            right_bumper: pressed(self.right_bumper),
            bumper_invalid: invalid(self.left_bumper) || invalid(self.right_bumper),
            left_tacho: tacho(self.left_wheel),
            right_tacho: tacho(self.right_wheel),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_ports_match_the_reference_recipes() {
        // Wheels B, C; bumpers on inputs 2 and 3 (0-based 1, 2).
        let p = ObservationPlan::new(2, 1, 2, 1, 55);
        assert_eq!(
            p.reads,
            vec![
                IoRead {
                    module: Module::Output,
                    offset: 32,
                    len: 36
                },
                IoRead {
                    module: Module::Input,
                    offset: 30,
                    len: 27
                },
            ]
        );
    }

    #[test]
    fn far_apart_wheels_split_on_usb_but_not_on_bluetooth() {
        assert_eq!(ObservationPlan::new(0, 2, 0, 3, 55).reads.len(), 4);
        assert_eq!(ObservationPlan::new(0, 2, 0, 3, 119).reads.len(), 2);
    }

    #[test]
    fn picks_fields_by_absolute_offset() {
        let p = ObservationPlan::new(2, 1, 2, 1, 55);
        let mut out = vec![0u8; 36];
        out[0..4].copy_from_slice(&(-5i32).to_le_bytes()); // B at 32
        out[32..36].copy_from_slice(&1234i32.to_le_bytes()); // C at 64
        let mut inp = vec![0u8; 27];
        inp[0] = 1; // port 1 SensorBoolean at 30
        inp[20] = 0; // port 2 SensorBoolean at 50
        inp[26] = 1; // port 2 InvalidData at 56
        let got = p.pick(&[out, inp]).unwrap();
        assert_eq!(got.right_tacho, -5);
        assert_eq!(got.left_tacho, 1234);
        assert!(got.right_bumper);
        assert!(!got.left_bumper);
        assert!(got.bumper_invalid);
    }

    #[test]
    fn short_data_is_an_error_not_a_panic() {
        let p = ObservationPlan::new(2, 1, 2, 1, 55);
        assert!(p.pick(&[vec![0; 10], vec![0; 27]]).is_err());
    }
}
