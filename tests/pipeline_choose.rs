#![allow(clippy::unwrap_used)]
//! `pipeline::choose`, the call a run makes once it knows the brick's address: it reads the
//! probe store (here given explicitly to `choose_with`: the tests share one process, whose
//! environment they must not change) and turns `--pipeline auto|on|off` into a plan and a
//! reason.

use nxt_learn::link::LinkKind;
use nxt_learn::pipeline::{self, PipelineMode, ProbeRecord, ProbeStore, Target};

fn record(addr: &str, ok: bool) -> ProbeRecord {
    ProbeRecord {
        bt_address: addr.into(),
        transport: LinkKind::Bluetooth,
        ok,
        passed: if ok { 200 } else { 0 },
        observations: 200,
        pipelined_ms: ok.then_some(48.0),
        one_at_a_time_ms: Some(121.0),
        date: "2026-12-17T12:00:00Z".into(),
        detail: if ok {
            "fine".into()
        } else {
            "pipelined observation 1 of 200: no reply within 1s".into()
        },
    }
}

#[test]
fn choose_reads_the_probe_store() {
    let dir = tempfile::tempdir().unwrap();
    let choose = |mode, transport, addr: &str, sim| {
        pipeline::choose_with(
            Ok(ProbeStore::in_dir(dir.path())),
            mode,
            transport,
            addr,
            sim,
        )
    };
    let sim = Target::Sim {
        drops_back_to_back: false,
        bluetooth_timing: true,
    };
    let (good, bad, unknown) = (
        "00:16:53:00:00:0A",
        "00:16:53:00:00:0B",
        "00:16:53:00:00:0C",
    );
    let store = ProbeStore::in_dir(dir.path());
    store.put(&record(good, true)).unwrap();
    store.put(&record(bad, false)).unwrap();

    let c = choose(PipelineMode::Auto, LinkKind::Bluetooth, good, sim);
    assert!(c.pipelined, "{c:?}");
    // Addresses compare case-blind (GETDEVICEINFO and users spell them differently).
    let c = choose(
        PipelineMode::Auto,
        LinkKind::Bluetooth,
        &bad.to_lowercase(),
        sim,
    );
    assert!(!c.pipelined, "{c:?}");
    assert!(c.reason.contains("pipelining not reliable"), "{c:?}");
    assert!(c.reason.contains("no reply within 1s"), "{c:?}");
    let c = choose(PipelineMode::Auto, LinkKind::Bluetooth, unknown, sim);
    assert!(
        !c.pipelined && c.reason.contains("no pipelining probe"),
        "{c:?}"
    );
    assert!(choose(PipelineMode::On, LinkKind::Bluetooth, bad, sim).pipelined);
    assert!(!choose(PipelineMode::Off, LinkKind::Bluetooth, good, sim).pipelined);
    // The sim and replay links do not consult the store.
    assert!(choose(PipelineMode::Auto, LinkKind::Sim, bad, sim).pipelined);

    // An unreadable store falls back to three round trips and says why.
    std::fs::write(store.path(), "{").unwrap();
    let c = choose(PipelineMode::Auto, LinkKind::Bluetooth, good, sim);
    assert!(!c.pipelined && c.reason.contains("cannot read"), "{c:?}");
}
