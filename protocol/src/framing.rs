//! Bluetooth / serial framing: every telegram goes with a 2-byte little-endian length prefix
//! (USB has none). [`frame`] adds the prefix; [`Reassembler`] turns a byte stream that
//! arrives in arbitrary chunks back into telegrams.
//!
//! A header is *plausible* when its length is in `1..=max_len` and the first body byte is a
//! valid telegram type (0x00, 0x01, 0x02, 0x80, 0x81). On an implausible header the
//! reassembler reports one [`FramingError`] and then skips bytes one at a time until the
//! next plausible header: it resynchronises instead of giving up, as the firmware (which
//! trusts the prefix and can desynchronise forever) does not.

use crate::opcode::is_valid_type;

/// Default largest telegram: the 64-byte direct-command limit.
pub const DEFAULT_MAX_LEN: u16 = 64;
/// Largest telegram the brick's Bluetooth buffer takes (system file transfers).
pub const BT_MAX_LEN: u16 = 128;

/// A framing failure.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FramingError {
    /// [`frame`] was given a telegram that a 2-byte prefix cannot describe.
    #[error("telegram of {len} bytes is too long for a 2-byte length prefix (max 65535)")]
    TooLong {
        /// The telegram length.
        len: usize,
    },
    /// A length prefix of 0 or above the maximum; the reassembler now skips to the next
    /// plausible header.
    #[error("length prefix {len} is outside 1..={max}; skipping to the next plausible frame")]
    BadLength {
        /// The prefix value.
        len: u16,
        /// The configured maximum.
        max: u16,
    },
    /// A length in range followed by a byte that is not a telegram type; the reassembler now
    /// skips to the next plausible header.
    #[error("length prefix {len} followed by 0x{type_byte:02X}, not a telegram type; skipping to the next plausible frame")]
    BadType {
        /// The prefix value.
        len: u16,
        /// The byte after the prefix.
        type_byte: u8,
    },
}

/// Appends the 2-byte little-endian length and then `telegram` to `out`.
pub fn frame(telegram: &[u8], out: &mut Vec<u8>) -> Result<(), FramingError> {
    let len = u16::try_from(telegram.len()).map_err(|_| FramingError::TooLong {
        len: telegram.len(),
    })?;
    out.reserve(telegram.len() + 2);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(telegram);
    Ok(())
}

/// The telegram framed into a new vector; see [`frame`].
pub fn framed(telegram: &[u8]) -> Result<Vec<u8>, FramingError> {
    let mut v = Vec::with_capacity(telegram.len() + 2);
    frame(telegram, &mut v)?;
    Ok(v)
}

/// Incremental reassembly of length-prefixed telegrams.
///
/// Calling order: after each [`Reassembler::handle_bytes`] call [`Reassembler::poll_telegram`]
/// until it returns `None`. Each `Some(Ok(t))` is one telegram (without its prefix); each
/// `Some(Err(_))` reports the start of a run of skipped garbage (one error per run). Chunking
/// does not matter: the prefix may be split from the body, and one chunk may hold several
/// telegrams.
///
/// Memory: once `poll_telegram` has returned `None`, at most `max_len + 1` bytes stay
/// buffered (one incomplete frame). A caller that times out on a half-received telegram
/// calls [`Reassembler::reset`]. No clock here.
#[derive(Debug, Clone)]
pub struct Reassembler {
    buf: Vec<u8>,
    /// Start of the unconsumed bytes in `buf`; compacted lazily to keep pushes cheap.
    start: usize,
    max_len: u16,
    /// True while skipping garbage, so that a run of garbage yields one error.
    skipping: bool,
}

impl Default for Reassembler {
    fn default() -> Self {
        Self::new()
    }
}

impl Reassembler {
    /// A reassembler for telegrams of up to 64 bytes (the direct-command limit).
    pub fn new() -> Self {
        Self::with_max_len(DEFAULT_MAX_LEN)
    }

    /// A reassembler for telegrams of up to `max_len` bytes (at least 1): the brick side
    /// uses [`BT_MAX_LEN`] to accept system telegrams up to the Bluetooth buffer.
    pub fn with_max_len(max_len: u16) -> Self {
        Reassembler {
            buf: Vec::new(),
            start: 0,
            max_len: max_len.max(1),
            skipping: false,
        }
    }

    /// The configured maximum telegram length.
    pub fn max_len(&self) -> u16 {
        self.max_len
    }

    /// Bytes received but not yet returned or skipped.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Drops everything buffered (e.g. after a reply timeout).
    pub fn reset(&mut self) {
        self.buf.clear();
        self.start = 0;
        self.skipping = false;
    }

    /// Feeds bytes from the stream, in any chunking.
    pub fn handle_bytes(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete telegram, a framing error, or `None` when more bytes are needed.
    pub fn poll_telegram(&mut self) -> Option<Result<Vec<u8>, FramingError>> {
        loop {
            let pending = &self.buf[self.start..];
            let [lo, hi, rest @ ..] = pending else {
                return None;
            };
            let len = u16::from_le_bytes([*lo, *hi]);
            let error = if len == 0 || len > self.max_len {
                FramingError::BadLength {
                    len,
                    max: self.max_len,
                }
            } else {
                let &type_byte = rest.first()?;
                if is_valid_type(type_byte) {
                    let total = 2 + usize::from(len);
                    if pending.len() < total {
                        return None;
                    }
                    let telegram = pending[2..total].to_vec();
                    self.start += total;
                    self.skipping = false;
                    if self.start == self.buf.len() {
                        self.buf.clear();
                        self.start = 0;
                    }
                    return Some(Ok(telegram));
                }
                FramingError::BadType { len, type_byte }
            };
            self.start += 1;
            if !self.skipping {
                self.skipping = true;
                return Some(Err(error));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(r: &mut Reassembler) -> Vec<Result<Vec<u8>, FramingError>> {
        std::iter::from_fn(|| r.poll_telegram()).collect()
    }

    #[test]
    fn battery_example_frames_and_reassembles_byte_by_byte() {
        assert_eq!(framed(&[0x00, 0x0B]).unwrap(), [0x02, 0x00, 0x00, 0x0B]);
        let stream = [0x05, 0x00, 0x02, 0x0B, 0x00, 0x28, 0x23];
        let mut r = Reassembler::new();
        let mut out = Vec::new();
        for b in stream {
            r.handle_bytes(&[b]);
            out.extend(drain(&mut r));
        }
        assert_eq!(out, vec![Ok(vec![0x02, 0x0B, 0x00, 0x28, 0x23])]);
        assert_eq!(r.buffered(), 0);
    }

    #[test]
    fn several_telegrams_in_one_chunk() {
        let mut stream = framed(&[0x80, 0x0D]).unwrap();
        stream.extend(framed(&[0x00, 0x0B]).unwrap());
        let mut r = Reassembler::new();
        r.handle_bytes(&stream);
        assert_eq!(
            drain(&mut r),
            vec![Ok(vec![0x80, 0x0D]), Ok(vec![0x00, 0x0B])]
        );
    }

    #[test]
    fn garbage_gives_one_error_then_resyncs() {
        let mut r = Reassembler::new();
        r.handle_bytes(&[0xFF, 0xFF, 0xFF, 0x00, 0x00]);
        r.handle_bytes(&framed(&[0x00, 0x0B]).unwrap());
        let out = drain(&mut r);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(matches!(
            out[0],
            Err(FramingError::BadLength {
                len: 0xFFFF,
                max: 64
            })
        ));
        assert_eq!(out[1], Ok(vec![0x00, 0x0B]));
    }

    #[test]
    fn bad_type_is_rejected_and_max_is_configurable() {
        let mut r = Reassembler::new();
        r.handle_bytes(&[0x02, 0x00, 0x55, 0x0B]);
        assert_eq!(
            r.poll_telegram(),
            Some(Err(FramingError::BadType {
                len: 2,
                type_byte: 0x55
            }))
        );
        let body = vec![0x01; 100];
        let mut small = Reassembler::new();
        small.handle_bytes(&framed(&body).unwrap());
        assert!(matches!(
            small.poll_telegram(),
            Some(Err(FramingError::BadLength { len: 100, .. }))
        ));
        let mut big = Reassembler::with_max_len(BT_MAX_LEN);
        big.handle_bytes(&framed(&body).unwrap());
        assert_eq!(big.poll_telegram(), Some(Ok(body)));
    }
}
