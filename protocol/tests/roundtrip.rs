#![allow(clippy::unwrap_used)]
//! Round trips across the two sides of the protocol: host `Request::encode` → brick
//! `decode_request`, and brick `encode_reply` → host `decode_reply`, for every request and
//! reply type; plus the Bluetooth framing under arbitrary chunking and after garbage.

mod common;

use nxt_protocol::*;
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

/// Splits `bytes` at the given cut points (taken modulo the length).
fn chunks(bytes: &[u8], cuts: &[usize]) -> Vec<Vec<u8>> {
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    points.push(0);
    points.push(bytes.len());
    points.sort_unstable();
    points
        .windows(2)
        .map(|w| bytes[w[0]..w[1]].to_vec())
        .collect()
}

fn feed(r: &mut Reassembler, parts: &[Vec<u8>]) -> Vec<Result<Vec<u8>, FramingError>> {
    let mut out = Vec::new();
    for part in parts {
        r.handle_bytes(part);
        while let Some(t) = r.poll_telegram() {
            out.push(t);
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4096, rng_seed: RngSeed::Fixed(0x0f0f), ..ProptestConfig::default() })]

    #[test]
    fn request_encode_then_brick_decode(req in common::request(), reply_required in any::<bool>()) {
        let mut buf = vec![0xEE];
        let enc = req.encode(reply_required, &mut buf).unwrap();
        prop_assert_eq!(enc.len, buf.len() - 1);
        prop_assert_eq!(enc.expects_reply, reply_required);
        prop_assert!(enc.len <= 64, "telegram of {} bytes", enc.len);
        let dec = decode_request(&buf[1..]).unwrap();
        prop_assert_eq!(dec.reply_required, reply_required);
        prop_assert_eq!(dec.request, req);
    }

    #[test]
    fn reply_encode_then_host_decode((req, reply) in common::request_and_reply()) {
        let bytes = reply.to_bytes(req.opcode(), Status::SUCCESS).unwrap();
        prop_assert!(bytes.len() <= req.max_reply_len());
        if let Some(len) = req.reply_len() {
            prop_assert_eq!(bytes.len(), len);
        }
        prop_assert_eq!(decode_reply(&req, &bytes).unwrap(), reply);
    }

    #[test]
    fn any_nonzero_status_decodes_as_brick_error(
        (req, reply) in common::request_and_reply(),
        status in 1u8..=255,
        zero_filled in any::<bool>(),
    ) {
        let status = Status(status);
        let bytes = if zero_filled {
            error_reply_for(&req, status, 119)
        } else {
            reply.to_bytes(req.opcode(), status).unwrap()
        };
        prop_assert_eq!(decode_reply(&req, &bytes), Err(ReplyError::Brick { status }));
    }

    #[test]
    fn framed_telegrams_survive_any_chunking(
        telegrams in vec(common::request(), 1..6),
        cuts in vec(any::<usize>(), 0..12),
    ) {
        let mut stream = Vec::new();
        let mut expected = Vec::new();
        for req in &telegrams {
            let t = req.to_bytes(true).unwrap();
            frame(&t, &mut stream).unwrap();
            expected.push(Ok(t));
        }
        let mut r = Reassembler::new();
        prop_assert_eq!(feed(&mut r, &chunks(&stream, &cuts)), expected);
        prop_assert_eq!(r.buffered(), 0);
    }

    /// Garbage made of bytes 0x41..=0x7F cannot contain a plausible header: any two of them
    /// read as a length ≥ 0x4141, a garbage byte followed by the frame's length byte L ≥ 2
    /// reads as ≥ 0x0241, and none is a telegram type. So exactly one framing error is
    /// reported, and then the frame comes out whole, however the stream is chunked.
    #[test]
    fn reassembler_resyncs_after_garbage_that_cannot_look_like_a_frame(
        garbage in vec(0x41u8..=0x7F, 1..200),
        req in common::request(),
        cuts in vec(any::<usize>(), 0..12),
        bt in any::<bool>(),
    ) {
        let t = req.to_bytes(false).unwrap();
        let mut stream = garbage.clone();
        frame(&t, &mut stream).unwrap();
        let mut r = if bt { Reassembler::with_max_len(framing::BT_MAX_LEN) } else { Reassembler::new() };
        let out = feed(&mut r, &chunks(&stream, &cuts));
        prop_assert_eq!(out.len(), 2, "{:?}", out);
        prop_assert!(out[0].is_err());
        prop_assert_eq!(&out[1], &Ok(t));
        prop_assert_eq!(r.buffered(), 0);
    }

    /// With fully arbitrary garbage a plausible-looking header may swallow the frame, so the
    /// claim is weaker: after the garbage and the frame, feeding `max_len + 2` zero bytes (a
    /// zero length is never plausible) and then the frame again always yields that frame as
    /// the last output, and nothing stays buffered.
    #[test]
    fn reassembler_recovers_after_arbitrary_garbage(
        garbage in vec(any::<u8>(), 0..300),
        req in common::request(),
        cuts in vec(any::<usize>(), 0..12),
    ) {
        let t = req.to_bytes(true).unwrap();
        let mut stream = garbage;
        frame(&t, &mut stream).unwrap();
        stream.extend(std::iter::repeat_n(0u8, 66));
        frame(&t, &mut stream).unwrap();
        let mut r = Reassembler::new();
        let out = feed(&mut r, &chunks(&stream, &cuts));
        prop_assert_eq!(out.last(), Some(&Ok(t)));
        prop_assert_eq!(r.buffered(), 0);
    }
}
