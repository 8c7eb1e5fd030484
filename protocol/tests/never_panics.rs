#![allow(clippy::unwrap_used)]
//! The decoders and the reassembler never panic on arbitrary bytes and always return a value
//! or a typed error: 100 000 cases (the test profile builds nxt-protocol with opt-level 3).
//!
//! Inputs mix fully random bytes with byte strings that start like a real telegram (valid
//! type byte, known opcode, success status) followed by random bytes, so that the field
//! parsers past the header checks are exercised too, not only the first-byte rejections.

mod common;

use nxt_protocol::*;
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

const OPCODES: &[u8] = &[
    0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E, 0x0F,
    0x10, 0x11, 0x12, 0x13, 0x21, 0x88, 0x90, 0x91, 0x92, 0x94, 0x95, 0x9B,
];

/// Random bytes, or a plausible header followed by random bytes.
fn telegram_like(first: &'static [u8]) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        vec(any::<u8>(), 0..140),
        (
            prop::sample::select(first),
            prop::sample::select(OPCODES),
            vec(any::<u8>(), 0..80)
        )
            .prop_map(|(t, op, mut rest)| {
                let mut v = vec![t, op];
                v.append(&mut rest);
                v
            }),
    ]
}

fn check_request_decoder(bytes: &[u8]) -> Result<(), TestCaseError> {
    match decode_request(bytes) {
        Ok(d) => {
            // Decoding is stable: what the brick understood re-encodes (when the host
            // encoder accepts it) to a telegram that decodes to the same request.
            if let Ok(again) = d.request.to_bytes(d.reply_required) {
                prop_assert_eq!(decode_request(&again).unwrap(), d);
            }
        }
        Err(e) => {
            let _ = e.to_string();
            if let Some(reply) = e.error_reply() {
                prop_assert!(reply.len() >= 3 && reply[0] == 0x02);
            }
        }
    }
    Ok(())
}

fn check_reply_decoder(req: &Request, bytes: &[u8]) -> Result<(), TestCaseError> {
    match decode_reply(req, bytes) {
        Ok(reply) => {
            // A reply the host accepted re-encodes to the same bytes, except for the bytes
            // the decoder deliberately drops (padding after a count or a name's NUL).
            let again = reply.to_bytes(req.opcode(), Status::SUCCESS).unwrap();
            prop_assert_eq!(again.len(), bytes.len());
            prop_assert_eq!(decode_reply(req, &again).unwrap(), reply);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 100_000, rng_seed: RngSeed::Fixed(0x0b17), ..ProptestConfig::default() })]

    #[test]
    fn decoders_and_reassembler_never_panic(
        request_bytes in telegram_like(&[0x00, 0x01, 0x80, 0x81]),
        req in common::request(),
        reply_tail in vec(any::<u8>(), 0..140),
        reply_prefix in 0usize..4,
        stream in vec(any::<u8>(), 0..300),
        cuts in vec(any::<usize>(), 0..8),
        max_len in prop::sample::select(&[1u16, 64, 128, 1024][..]),
    ) {
        check_request_decoder(&request_bytes)?;

        // Reply: random, or with 1–3 header bytes right (type, opcode, success status).
        let header = [0x02, req.opcode(), 0x00];
        let mut reply_bytes = header[..reply_prefix.min(3)].to_vec();
        reply_bytes.extend(&reply_tail);
        check_reply_decoder(&req, &reply_bytes)?;

        let mut r = Reassembler::with_max_len(max_len);
        let mut points: Vec<usize> = cuts.iter().map(|c| c % (stream.len() + 1)).collect();
        points.extend([0, stream.len()]);
        points.sort_unstable();
        for w in points.windows(2) {
            r.handle_bytes(&stream[w[0]..w[1]]);
            while let Some(t) = r.poll_telegram() {
                match t {
                    Ok(t) => prop_assert!(!t.is_empty() && t.len() <= usize::from(max_len)),
                    Err(e) => { let _ = e.to_string(); }
                }
            }
            // Bounded memory: at most one incomplete frame stays buffered.
            prop_assert!(r.buffered() <= usize::from(max_len) + 1, "buffered {}", r.buffered());
        }
    }
}
