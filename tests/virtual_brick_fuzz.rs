#![allow(clippy::unwrap_used)]
//! Arbitrary telegrams never panic the virtual brick, and every reply-required telegram the
//! firmware would take gets exactly one reply echoing its opcode. The generator leans on real
//! opcodes and module IDs so that WRITE IO MAP garbage reaches deep module state.

use std::time::Duration;

use nxt_learn::sim::firmware::{Interface, SimOptions, VirtualBrick};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn telegram() -> impl Strategy<Value = Vec<u8>> {
    let ty = prop_oneof![
        Just(0x00u8),
        Just(0x01),
        Just(0x80),
        Just(0x81),
        any::<u8>()
    ];
    let op = prop_oneof![
        0x00u8..=0x21,
        Just(0x88),
        Just(0x90),
        Just(0x91),
        Just(0x92),
        Just(0x94),
        Just(0x95),
        Just(0x98),
        Just(0x9B),
        any::<u8>(),
    ];
    let module = prop_oneof![
        Just([0x01u8, 0x00, 0x02, 0x00]),
        Just([0x01, 0x00, 0x03, 0x00]),
        Just([0x01, 0x00, 0x0B, 0x00]),
        Just([0x01, 0x00, 0x0C, 0x00]),
        any::<[u8; 4]>(),
    ];
    (
        ty,
        op,
        prop::collection::vec(0u8..4, 0..2),
        module,
        prop::collection::vec(any::<u8>(), 0..130),
    )
        .prop_map(|(ty, op, port, module, rest)| {
            let mut t = vec![ty, op];
            t.extend_from_slice(&port);
            if matches!(op, 0x94 | 0x95) {
                t.truncate(2);
                t.extend_from_slice(&module);
            }
            t.extend_from_slice(&rest);
            t
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: RngSeed::Fixed(0xb71c), ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_telegrams_never_panic(
        ts in prop::collection::vec((telegram(), any::<bool>(), 0u64..40), 1..40)
    ) {
        let mut b = VirtualBrick::new(SimOptions::default()).unwrap();
        let mut t = Duration::ZERO;
        for (tel, bt, gap) in ts {
            let iface = if bt { Interface::Bluetooth } else { Interface::Usb };
            b.receive(t, iface, tel.clone());
            while b.pending(iface) > 0 {
                b.run_pass();
            }
            let takes = tel.len() >= 2 && tel.len() <= iface.buffer_len();
            let wants = takes && matches!(tel[0], 0x00 | 0x01);
            match b.poll_reply() {
                Some((_, i, r)) => {
                    prop_assert!(wants, "reply {:02x?} to {:02x?}", r, tel);
                    prop_assert_eq!(i, iface);
                    prop_assert_eq!(r[0], 0x02);
                    prop_assert_eq!(r[1], tel[1]);
                    prop_assert!(r.len() >= 3 && r.len() <= iface.buffer_len());
                }
                None => prop_assert!(!wants || b.is_asleep(), "no reply to {:02x?}", tel),
            }
            t = b.now() + Duration::from_millis(gap);
            b.run_until(t);
        }
    }
}
