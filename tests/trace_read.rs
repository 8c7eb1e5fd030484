#![allow(clippy::unwrap_used)]
//! `read_trace` on hostile input: arbitrary bytes, and a valid trace cut or damaged anywhere,
//! never panic; the result is a trace or an error naming the file.

use std::io::Write;

use nxt_learn::link::LinkKind;
use nxt_learn::trace::{read_trace, StepRecord, TraceHeader, TraceWriter};
use proptest::prelude::*;

fn sample_bytes() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.jsonl");
    let h = TraceHeader::new("wander1", "name = \"wander1\"\n", "sim", LinkKind::Sim, 9);
    let w = TraceWriter::create(&p, &h).unwrap();
    for n in 0..4u64 {
        w.exchange(
            n * 250_000 + 900,
            &[0x00, 0x07, n as u8],
            Some(&[0x02, 0x07, 0x00, 0x11]),
        )
        .unwrap();
        w.step(&StepRecord {
            step: n,
            t_us: n * 250_000,
            left_bumper: n == 2,
            right_bumper: false,
            sonar_cm: 30,
            left_tacho: 100 * n as i32,
            right_tacho: 90 * n as i32,
            left_delta: 100,
            right_delta: 90,
            state: 0,
            action: 3,
            reward: 1.0,
            config_version: 1,
            period_us: 250_000,
            observe_us: 800,
            gap_us: None,
            pose: Some([10.0, 20.0, 0.5]),
        })
        .unwrap();
    }
    w.event(3, nxt_learn::trace::TraceEvent::Stop, "done")
        .unwrap();
    drop(w);
    std::fs::read(&p).unwrap()
}

fn read_bytes(bytes: &[u8]) -> Result<usize, String> {
    let mut f = tempfile::NamedTempFile::new().unwrap();
    f.write_all(bytes).unwrap();
    f.flush().unwrap();
    let path = f.path().display().to_string();
    read_trace(f.path()).map(|t| t.records.len()).map_err(|e| {
        // Every error names the file.
        let m = e.to_string();
        assert!(m.contains(&path), "{m}");
        m
    })
}

proptest! {
    // A fixed seed keeps the run deterministic; no regression files are written into tests/.
    #![proptest_config(ProptestConfig {
        cases: 256,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x7ace),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let _ = read_bytes(&bytes);
    }

    #[test]
    fn a_trace_cut_anywhere_reads_or_fails_cleanly(cut in 0usize..2000) {
        let full = sample_bytes();
        let cut = cut.min(full.len());
        match read_bytes(&full[..cut]) {
            // Cut inside the header: an error; anywhere else: the complete lines survive.
            Ok(n) => prop_assert!(n <= 9),
            Err(e) => prop_assert!(cut < full.iter().position(|&b| b == b'\n').unwrap() + 1, "{}", e),
        }
    }

    #[test]
    fn a_changed_byte_never_panics(at in 0usize..2000, byte in any::<u8>()) {
        let mut bytes = sample_bytes();
        let at = at % bytes.len();
        bytes[at] = byte;
        let _ = read_bytes(&bytes);
    }
}

#[test]
fn cutting_after_a_complete_line_loses_nothing_before_it() {
    let full = sample_bytes();
    let text = String::from_utf8(full.clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // Header + 4 exchanges + 4 steps + 1 event.
    assert_eq!(lines.len(), 10);
    let keep: usize = lines[..6].iter().map(|l| l.len() + 1).sum();
    assert_eq!(read_bytes(&full[..keep]).unwrap(), 5);
    // Half of the next line as well: tolerated, same records.
    assert_eq!(read_bytes(&full[..keep + 7]).unwrap(), 5);
}
