//! The Bluetooth UART's transmit side as the firmware drives it: what happens to a reply the
//! interpreter produces while earlier replies are still going out to the BlueCore chip.
//!
//! From schodet/nxt-firmware (commit f309220), `src/d_bt.r` and `src/c_comm.c`:
//!
//! * `cCommReceivedBtData` (c_comm.c 1199–1250) runs once per `cCommCtrl` pass. It takes **one**
//!   complete message from the receive DMA buffer (`BTReceivedData`, d_bt.r 215–335, stops
//!   after the first message whose length prefix is satisfied and leaves the rest of the chunk
//!   for the next pass), interprets it, and hands any reply to `dBtSendMsg` (c_comm.c 1244).
//!   So several telegrams arriving in one Bluetooth chunk are served one per 1 ms pass, in
//!   order; the queueing is [`super::VirtualBrick::receive`]'s.
//! * `BTSendMsg` (d_bt.r 192–212) copies the reply, behind its 2-byte length (`LengthSize` 2 in
//!   stream mode, d_bt.r 146–149), into one of two DMA out-buffers and writes it to the PDC's
//!   *next* transmit pointer/counter (`TNPR`/`TNCR`). The PDC has two slots: the one sending
//!   (`TCR`) and the next one (`TNCR`), which it promotes when the first finishes.
//! * `AVAILOutBuf` (d_bt.r 168–175) reports 256 bytes free when `TNCR` is 0 and **0** otherwise;
//!   `BTSendMsg` then copies only `if (BytesToSend < (Avail - 1))`, which is false for 0. There
//!   is no retry and no error: **a reply produced while one reply is being sent and another
//!   waits in the next slot is dropped.** A reply produced while only one is being sent is
//!   queued behind it.
//! * The UART runs at 460.8 kbaud, 8N1 (d_bt.r 34 `BAUD_RATE`), so a reply of n bytes occupies
//!   the line for (n + 2) × 10 / 460 800 s (≈ 1 ms for a 36-byte READ IO MAP reply) unless the
//!   BlueCore chip holds CTS (hardware handshake, `AT91C_US_USMODE_HWHSH`), which the
//!   firmware cannot see and this model does not guess: [`BtUart::held`] models a chip that
//!   does, for the `drop-back-to-back` fault.
//!
//! USB has no such slot race: `dUsbWrite` (d_usb.c 326–372) busy-waits until the host has
//! taken each 64-byte packet (or a timeout), and `dUsbRead` (d_usb.c 283–324) reads one packet
//! per pass, so the interface never drops a reply it produced. Key type: [`BtUart`].

use std::collections::VecDeque;
use std::time::Duration;

/// The firmware's UART rate to the BlueCore chip (d_bt.r `BAUD_RATE`).
pub const BAUD: u64 = 460_800;

/// The transmit slots of the Bluetooth UART.
#[derive(Debug, Clone)]
pub struct BtUart {
    /// How many replies may be in the PDC at once (2: sending + next).
    slots: usize,
    /// Least time a reply occupies the line (CTS held by the radio); zero on the firmware model.
    hold: Duration,
    /// End times of the replies in the slots, oldest first.
    in_flight: VecDeque<Duration>,
    /// Replies dropped so far.
    dropped: u64,
}

impl Default for BtUart {
    fn default() -> Self {
        Self::firmware()
    }
}

/// What the UART does with one reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Sent; it starts this long after it was produced (zero unless queued behind another).
    Sent {
        /// Wait in the next slot before its first byte goes out.
        queued: Duration,
    },
    /// Both slots were busy: `BTSendMsg` dropped it.
    Dropped,
}

impl BtUart {
    /// The firmware's two PDC slots at 460.8 kbaud, no CTS hold.
    pub fn firmware() -> Self {
        Self {
            slots: 2,
            hold: Duration::ZERO,
            in_flight: VecDeque::new(),
            dropped: 0,
        }
    }

    /// A brick whose radio holds CTS for `hold` per reply and whose next slot is never free
    /// in time: any reply produced while an earlier one is still going out is dropped. Not
    /// what the stock firmware does with a healthy radio; the `drop-back-to-back` fault, so
    /// that a pipelining probe can be shown to fail.
    pub fn held(hold: Duration) -> Self {
        Self {
            slots: 1,
            hold,
            ..Self::firmware()
        }
    }

    /// Time a reply of `len` bytes (without its length prefix) occupies the line.
    pub fn line_time(&self, len: usize) -> Duration {
        let bits = (len as u64 + 2) * 10;
        Duration::from_micros(bits * 1_000_000 / BAUD).max(self.hold)
    }

    /// `dBtSendMsg` of a `len`-byte reply at `now` (the pass that produced it).
    pub fn offer(&mut self, now: Duration, len: usize) -> Offer {
        while self.in_flight.front().is_some_and(|&end| end <= now) {
            self.in_flight.pop_front();
        }
        if self.in_flight.len() >= self.slots {
            self.dropped += 1;
            return Offer::Dropped;
        }
        let start = self.in_flight.back().map_or(now, |&end| end.max(now));
        self.in_flight.push_back(start + self.line_time(len));
        Offer::Sent {
            queued: start - now,
        }
    }

    /// Replies dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn a_reply_behind_one_is_queued_and_behind_two_dropped() {
        let mut u = BtUart::firmware();
        // A full-size READ IO MAP reply (128 bytes) is on the line for ≈2.8 ms.
        assert_eq!(
            u.offer(Duration::ZERO, 128),
            Offer::Sent {
                queued: Duration::ZERO
            }
        );
        assert!(matches!(u.offer(MS, 128), Offer::Sent { queued } if queued > Duration::ZERO));
        assert_eq!(u.offer(2 * MS, 128), Offer::Dropped);
        assert_eq!(u.dropped(), 1);
        // Once the line drains, replies go again.
        assert_eq!(
            u.offer(10 * MS, 3),
            Offer::Sent {
                queued: Duration::ZERO
            }
        );
    }

    #[test]
    fn the_observation_batch_fits_the_two_slots() {
        // READ IO MAP replies of 36 and 27 data bytes and an LSREAD reply, one per pass.
        let mut u = BtUart::firmware();
        for (i, len) in [45usize, 36, 20].into_iter().enumerate() {
            assert!(matches!(u.offer(i as u32 * MS, len), Offer::Sent { .. }));
        }
        assert_eq!(u.dropped(), 0);
    }

    #[test]
    fn a_held_radio_drops_every_back_to_back_reply() {
        let mut u = BtUart::held(5 * MS);
        assert!(matches!(u.offer(Duration::ZERO, 45), Offer::Sent { .. }));
        assert_eq!(u.offer(MS, 36), Offer::Dropped);
        assert_eq!(u.offer(2 * MS, 20), Offer::Dropped);
        assert!(matches!(u.offer(6 * MS, 20), Offer::Sent { .. }));
    }
}
