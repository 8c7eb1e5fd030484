//! Tests of the run-directory files.

use super::*;

fn row(step: u64) -> StepRow {
    StepRow {
        step,
        t_ms: 250.0 * (step + 1) as f64,
        state: 1,
        action: 3,
        reward: -0.2,
        next_state: 0,
        left_bumper: true,
        right_bumper: false,
        sonar_cm: 255,
        left_delta: 170,
        right_delta: -12,
        period_ms: 250.0,
        observe_ms: 3.5,
        config_version: 2,
        exploit: false,
        gap_ms: None,
    }
}

#[test]
fn csv_rows_round_trip_and_resume_appends_without_second_header() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("steps.csv");
    let mut w = StepsCsv::open(&path).unwrap();
    w.push(&row(0)).unwrap();
    w.flush().unwrap();
    drop(w);
    let mut w = StepsCsv::open(&path).unwrap();
    let gapped = StepRow {
        gap_ms: Some(41.5),
        ..row(1)
    };
    w.push(&gapped).unwrap();
    w.flush().unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text.matches("step,t_ms").count(), 1);
    let (rows, bad) = read_steps(&path).unwrap();
    assert_eq!((rows, bad), (vec![row(0), gapped], 0));
    assert_eq!(STEPS_HEADER.split(',').count(), 16);
    // A row written before the gap column existed still reads.
    let old = row(2).to_csv();
    let old = &old[..old.rfind(',').unwrap()];
    assert_eq!(StepRow::from_csv(old), Some(row(2)));
}

#[test]
fn a_steps_line_is_written_as_before_and_anything_else_is_refused() {
    // The bytes the hand-written writer gave: times as {:.3}, the reward as {}, 0/1 flags.
    let gapped = StepRow {
        reward: 1.0,
        gap_ms: Some(41.5),
        ..row(3)
    };
    let line = "3,1000.000,1,3,1,0,1,0,255,170,-12,250.000,3.500,2,0,41.500";
    assert_eq!(gapped.to_csv(), line);
    assert_eq!(StepRow::from_csv(line), Some(gapped));
    let fields: Vec<&str> = line.split(',').collect();
    let refused = [
        ("a cut line", fields[..9].join(",")),
        ("too many fields", format!("{line},7")),
        (
            "a flag other than 0/1",
            line.replacen(",1,0,255,", ",2,0,255,", 1),
        ),
        ("a word for a number", line.replacen("1000.000", "soon", 1)),
        ("the header", STEPS_HEADER.to_string()),
        ("nothing", String::new()),
    ];
    for (what, text) in refused {
        assert_eq!(StepRow::from_csv(&text), None, "{what}: {text:?}");
    }
    // In a file, a line cut by a kill is counted and the rest is read.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("steps.csv");
    let cut = &line[..line.len() - 12];
    std::fs::write(&path, format!("{STEPS_HEADER}\n{line}\n\n{cut}")).unwrap();
    assert_eq!(
        read_steps(&path).unwrap(),
        (vec![StepRow::from_csv(line).unwrap()], 1)
    );
}

#[test]
fn datalog_matches_thesis_layout() {
    let q = QFile {
        nxt_learn: "0.1.0".into(),
        task: "wander1".into(),
        seed: 1,
        steps: 2001,
        states: vec!["s1".into(), "s2".into()],
        actions: vec!["a1".into(), "a2".into()],
        q: vec![vec![0.131, 2.5758], vec![-0.0448, 0.0166]],
        v: vec![2.5758, 0.0166],
        policy: vec![1, 1],
        visits: vec![vec![14, 26], vec![9, 157]],
        step_learned: Some(495),
        optimal: Some(true),
        ..QFile::default()
    };
    let m = datalog_m("2 States Task", &q, 10000.0);
    assert!(m.starts_with("% 2 States Task\n"));
    assert!(m.contains("NXTNumberOfSteps=2001;\n"));
    assert!(m.contains("Policy = [2 2 ];\n"));
    assert!(m.contains("V = [25758 166 ];\n"));
    assert!(m.contains("Q = [\n1310 25758\n-448 166\n];\n"));
    assert!(m.contains("exploration = [\n14 26\n9 157\n];\n"));
    assert!(m.ends_with("% Optimal Policy learned in step: 495\n"));
}

#[test]
fn truncate_keeps_header_and_earlier_steps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("steps.csv");
    let mut w = StepsCsv::open(&path).unwrap();
    for i in 0..5 {
        w.push(&row(i)).unwrap();
    }
    w.flush().unwrap();
    drop(w);
    // A kill cut the last line short.
    let mut t = std::fs::read_to_string(&path).unwrap();
    t.push_str("5,12");
    std::fs::write(&path, t).unwrap();
    truncate_after(&path, 3).unwrap();
    let (rows, bad) = read_steps(&path).unwrap();
    assert_eq!(bad, 0);
    assert_eq!(
        rows.iter().map(|r| r.step).collect::<Vec<_>>(),
        vec![0, 1, 2]
    );
    truncate_after(&dir.path().join("missing.csv"), 3).unwrap();
}

#[test]
fn policy_log_records_changes_only() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("policy.csv");
    let mut p = PolicyLog::open(&path).unwrap();
    p.observe(0, &[0, 0]).unwrap();
    p.observe(1, &[0, 0]).unwrap();
    p.observe(5, &[3, 0]).unwrap();
    p.flush().unwrap();
    let back = read_policy_log(&path).unwrap();
    assert_eq!(back, vec![(0, vec![0, 0]), (5, vec![3, 0])]);
}

#[test]
fn default_path_is_timestamped_and_safe() {
    let p = RunDir::default_path("configs/my task.toml");
    let name = p.file_name().unwrap().to_str().unwrap().to_string();
    assert!(name.ends_with("Z-my_task"), "{name}");
    assert!(!name.contains(':'));
}

proptest::proptest! {
    #[test]
    fn millis_are_written_as_the_float_formatter_writes_them(us in proptest::prelude::any::<i64>(), x in proptest::prelude::any::<f64>()) {
        for ms in [us as f64 / 1000.0, (us % 10_000_000_000) as f64 / 1000.0, x, x / 1e6] {
            let mut fast = String::new();
            push_millis(&mut fast, ms);
            proptest::prop_assert_eq!(fast, format!("{ms:.3}"));
        }
    }
}

#[test]
fn millis_edge_values_match_the_float_formatter() {
    for ms in [
        0.0,
        -0.0,
        0.0005,
        -0.0005,
        0.001,
        -0.001,
        999.9995,
        1e12,
        -1e12,
        1e12 - 0.001,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MIN_POSITIVE,
        250.0,
        7.0,
        41.5,
    ] {
        let mut fast = String::new();
        push_millis(&mut fast, ms);
        assert_eq!(fast, format!("{ms:.3}"), "{ms:e}");
    }
}
