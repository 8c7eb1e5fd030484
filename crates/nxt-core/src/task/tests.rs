//! Unit tests of task loading, states, rewards and diffs.

use super::*;

fn src(text: &str) -> ConfigSource {
    ConfigSource {
        origin: "test.toml".into(),
        path: None,
        text: text.into(),
    }
}

fn wander1_text() -> String {
    configs::find(ConfigKind::Top, "wander1").unwrap().text
}

/// The error `text` gives when loaded as `test.toml`.
fn load_error(text: &str) -> String {
    Task::from_source(&src(text)).unwrap_err().to_string()
}

/// The 1-based number of the first line of `text` that starts with `key`.
fn line_of(text: &str, key: &str) -> usize {
    let i = text.lines().position(|l| l.starts_with(key));
    i.unwrap_or_else(|| panic!("no line starts with {key:?}")) + 1
}

fn sensors(l: bool, r: bool, cm: u8) -> Sensors {
    Sensors {
        left_bumper: l,
        right_bumper: r,
        sonar_cm: cm,
    }
}

#[test]
fn shipped_tasks_load_with_thesis_sizes() {
    for (name, s, a, sonar) in [
        ("wander1", 4, 4, false),
        ("wander2", 5, 4, true),
        ("wander3", 16, 9, true),
    ] {
        let t = Task::load(name).unwrap();
        assert_eq!(
            (t.n_states(), t.n_actions(), t.uses_sonar()),
            (s, a, sonar),
            "{name}"
        );
        assert_eq!(t.step_ms(), 250);
        assert_eq!(t.learning().gamma, 0.9);
    }
    assert_eq!(Task::load("wander1").unwrap().action_powers(1), (-80, 80));
    assert_eq!(Task::load("wander3").unwrap().action_powers(8), (-50, -50));
    assert_eq!(Task::load("wander3").unwrap().default_world(), "scenario-c");
}

#[test]
fn states_follow_thesis_numbering() {
    let w1 = Task::load("wander1").unwrap();
    assert_eq!(w1.state(&sensors(false, false, 10), 0), 0);
    assert_eq!(w1.state(&sensors(true, false, 10), 0), 1);
    assert_eq!(w1.state(&sensors(false, true, 10), 0), 2);
    assert_eq!(w1.state(&sensors(true, true, 255), 0), 3);
    let w2 = Task::load("wander2").unwrap();
    assert_eq!(w2.state(&sensors(false, false, 25), 0), 0);
    assert_eq!(w2.state(&sensors(false, false, 26), 0), 4);
    assert_eq!(
        w2.state(&sensors(false, false, 255), 0),
        4,
        "no echo counts as far"
    );
    assert_eq!(w2.state(&sensors(true, false, 200), 0), 1);
    let w3 = Task::load("wander3").unwrap();
    assert_eq!(w3.state(&sensors(false, false, 25), 0), 0);
    assert_eq!(w3.state(&sensors(true, false, 50), 0), 5);
    assert_eq!(w3.state(&sensors(false, true, 75), 0), 10);
    assert_eq!(w3.state(&sensors(true, true, 76), 0), 15);
    assert_eq!(w3.state(&sensors(false, false, 255), 0), 12);
}

#[test]
fn reward_matches_table_4_3() {
    let t = Task::load("wander1").unwrap();
    let free = sensors(false, false, 100);
    assert_eq!(t.reward(&free, 31, 31), 1.0);
    assert_eq!(t.reward(&free, 30, 31), 0.1);
    assert_eq!(t.reward(&free, 31, -40), 0.1);
    assert_eq!(t.reward(&free, 0, 0), 0.0);
    assert_eq!(t.reward(&sensors(true, false, 0), 90, 90), -0.2);
    assert_eq!(t.reward(&sensors(true, true, 0), 90, 90), -0.7);
}

#[test]
fn optimal_sets_match_tables_3_3_and_5_2() {
    let w1 = Task::load("wander1").unwrap();
    assert_eq!(w1.is_optimal(&[3, 2, 1, 1]), Some(true));
    assert_eq!(w1.is_optimal(&[3, 2, 1, 2]), Some(true));
    assert_eq!(w1.is_optimal(&[3, 2, 1, 0]), Some(false));
    let w2 = Task::load("wander2").unwrap();
    assert_eq!(w2.is_optimal(&[2, 2, 1, 1, 3]), Some(true));
    assert_eq!(Task::load("wander3").unwrap().is_optimal(&[0; 16]), None);
}

#[test]
fn syntax_error_has_line_and_column() {
    let text = wander1_text().replace("gamma = 0.9", "gamma = = 0.9");
    let e = load_error(&text);
    let line = line_of(&text, "gamma");
    assert!(e.starts_with(&format!("test.toml:{line}:")), "{e}");
}

#[test]
fn bad_values_point_at_themselves() {
    let text = wander1_text().replace("gamma = 0.9", "gamma = 1.5");
    let e = load_error(&text);
    let line = line_of(&text, "gamma");
    assert_eq!(
        e,
        format!(
            "test.toml:{line}:9: learning.gamma must be in [0, 1), got 1.5 (the thesis uses 0.9)"
        )
    );

    let text = wander1_text().replace("left = 80\nright = 80", "left = 80\nright = 180");
    let e = load_error(&text);
    assert!(e.contains("motor power must be -100..=100, got 180"), "{e}");

    let text = wander1_text().replace("epsilon = 0.3", "epsilon = 1.3");
    let e = load_error(&text);
    assert!(
        e.contains("learning.epsilon must stay within [0, 1]"),
        "{e}"
    );

    let w3 = configs::find(ConfigKind::Top, "wander3").unwrap().text;
    let text = w3.replace("[25, 50, 75]", "[25, 75, 50]");
    let e = load_error(&text);
    assert!(e.contains("ascending, got 50 after 75"), "{e}");

    let text = wander1_text().replace("[learning]\n", "[learning]\nplanning = 10\n");
    assert_eq!(
        Task::from_source(&src(&text)).unwrap().learning().planning,
        10
    );
    let text = wander1_text().replace("[learning]\n", "[learning]\nplanning = 5000\n");
    let e = load_error(&text);
    let line = line_of(&text, "planning");
    assert!(
        e.starts_with(&format!(
            "test.toml:{line}:12: learning.planning must be at most 1000, got 5000"
        )),
        "{e}"
    );
    let text = wander1_text()
        .replace("[learning]\n", "[learning]\nplanning = 10\n")
        .replace("rule = \"q-learning\"", "rule = \"sarsa\"");
    let e = load_error(&text);
    assert!(
        e.contains("learning.planning 10 needs rule = \"q-learning\""),
        "{e}"
    );

    let text = wander1_text().replace("alpha = 0.02", "alpha = 0.02\nalhpa = 3");
    let e = load_error(&text);
    assert!(e.contains("alhpa"), "{e}");
}

#[test]
fn the_agent_and_its_keys_are_read_checked_and_tuned_live() {
    let mb = |extra: &str| {
        wander1_text().replace(
            "[learning]\n",
            &format!("[learning]\nagent = \"model-based\"\n{extra}"),
        )
    };
    let t = Task::from_source(&src(&mb("bonus = 2\n"))).unwrap();
    assert_eq!(t.learning().agent, params::AgentKind::ModelBased);
    assert_eq!(t.learning().bonus, 2.0);
    assert_eq!(
        Task::load("wander1").unwrap().learning().agent,
        params::AgentKind::Thesis
    );
    assert_eq!(Task::load("wander3").unwrap().learning().history, 1);
    assert_eq!(Task::load("wander2").unwrap().learning().history, 0);

    // A bad value is reported at its key's line and column.
    for (text, key, col, msg) in [
        (
            wander1_text().replace("[learning]\n", "[learning]\nagent = \"dqn\"\n"),
            "agent",
            9,
            "learning.agent: unknown agent \"dqn\"",
        ),
        (
            mb("bonus = -1\n"),
            "bonus",
            9,
            "learning.bonus must be in [0, 100]",
        ),
        (
            mb("pessimism = -0.5\n"),
            "pessimism",
            13,
            "learning.pessimism must be in [0, 100], got -0.5",
        ),
        (
            mb("history = 2\n"),
            "history",
            11,
            "learning.history must be in [0, 1], got 2",
        ),
        (
            mb("greedy_every = 1001\n"),
            "greedy_every",
            16,
            "learning.greedy_every must be in [0, 1000], got 1001",
        ),
        (
            mb("greedy_every = 3\nreplan = \"step\"\n"),
            "greedy_every",
            16,
            "learning.greedy_every takes turns by episode",
        ),
        (
            mb("greedy_every = 5\nselect_min_steps = 100001\n"),
            "select_min_steps",
            20,
            "learning.select_min_steps must be in [0, 100000], got 100001",
        ),
        (
            mb("select_min_steps = 100\n"),
            "select_min_steps",
            20,
            "learning.select_min_steps measures the greedy episodes: it needs greedy_every > 0",
        ),
        (
            mb("report_pessimism = inf\n"),
            "report_pessimism",
            20,
            "learning.report_pessimism must be in [0, 100], got inf",
        ),
        (
            mb("greedy_every = 5\nselect_min_steps = 100\nreport_pessimism = 1\n"),
            "report_pessimism",
            20,
            "learning.report_pessimism and select_min_steps both choose the policy a run keeps",
        ),
        (mb("explore = \"thompson\"\n"), "explore", 11, ""),
    ] {
        let e = load_error(&text);
        let line = line_of(&text, key);
        let want = format!("test.toml:{line}:{col}: {msg}");
        assert!(e.starts_with(&want), "{key}: want {want:?}, got {e:?}");
    }
    assert!(
        load_error(&mb("explore = \"thompson\"\n")).contains("thompson"),
        "the unknown explore value is named"
    );
    let text = mb("").replace("rule = \"q-learning\"", "rule = \"sarsa\"");
    let e = load_error(&text);
    assert!(
        e.contains("learning.agent \"model-based\" does not take rule = \"sarsa\""),
        "{e}"
    );

    // Live: the bonus and the other agent keys are tuned, the agent is not swapped.
    let a = Task::from_source(&src(&mb(""))).unwrap();
    for (extra, change) in [
        ("bonus = 1.5\n", "learning.bonus 4 → 1.5"),
        ("pessimism = 0.5\n", "learning.pessimism 0 → 0.5"),
        ("report_pessimism = 1\n", "learning.report_pessimism 0 → 1"),
        ("greedy_every = 3\n", "learning.greedy_every 0 → 3"),
        ("history = 1\n", "learning.history 0 → 1"),
        (
            "explore = \"posterior\"\n",
            "learning.explore optimism → posterior",
        ),
    ] {
        let b = Task::from_source(&src(&mb(extra))).unwrap();
        let changes: Vec<String> = a.diff(&b).unwrap().iter().map(|c| c.to_string()).collect();
        assert_eq!(changes, [change], "{extra:?}");
    }
    let p = Task::from_source(&src(&mb("pessimism = 0.5\n"))).unwrap();
    assert_eq!(p.learning().pessimism, 0.5);
    let g = Task::from_source(&src(&mb("greedy_every = 3\n"))).unwrap();
    let m = Task::from_source(&src(&mb("greedy_every = 3\nselect_min_steps = 100\n"))).unwrap();
    assert_eq!(m.learning().select_min_steps, 100);
    let changes: Vec<String> = g.diff(&m).unwrap().iter().map(|c| c.to_string()).collect();
    assert_eq!(changes, ["learning.select_min_steps 0 → 100"]);
    let e = a
        .diff(&Task::load("wander1").unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("the agent cannot change during a run"), "{e}");

    // --agent: the override is checked like the file.
    let fixed = wander1_text().replace("arithmetic = \"f64\"", "arithmetic = \"fixed:10000\"");
    let t = Task::from_source(&src(&fixed)).unwrap();
    let e = t
        .with_agent(Some(params::AgentKind::ModelBased))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--agent model-based: learning.agent \"model-based\" computes in f64"),
        "{e}"
    );
}

#[test]
fn diff_lists_tunable_changes_and_refuses_layout_changes() {
    let a = Task::load("wander1").unwrap();
    let text = wander1_text().replace("forward = 1.0", "forward = 1.5");
    let b = Task::from_source(&src(&text)).unwrap();
    let changes = a.diff(&b).unwrap();
    assert_eq!(changes.len(), 1);
    assert_eq!(changes[0].to_string(), "reward.forward 1 → 1.5");
    let c = Task::load("wander2").unwrap();
    let e = a.diff(&c).unwrap_err().to_string();
    assert!(
        e.contains("states changed (states differ: 4 (no contact"),
        "{e}"
    );
    let text = wander1_text().replace("name = \"forward\"", "name = \"ahead\"");
    let d = Task::from_source(&src(&text)).unwrap();
    let e = a.diff(&d).unwrap_err().to_string();
    assert!(e.contains("actions changed (actions differ"), "{e}");
    assert!(e.contains("ahead (80, 80)"), "{e}");
    assert!(a.diff(&a).unwrap().is_empty());
}

#[test]
fn model_reward_of_wander1_is_fig_3_4() {
    let t = Task::load("wander1").unwrap();
    let fig_3_4 = |a: usize, sp: usize| match sp {
        0 => [0.0, 0.1, 0.1, 1.0][a],
        1 | 2 => -0.2,
        _ => -0.7,
    };
    for a in 0..4 {
        for sp in 0..4 {
            assert_eq!(t.model_reward(a, sp), fig_3_4(a, sp), "a {a} s' {sp}");
        }
    }
    let w2 = Task::load("wander2").unwrap();
    assert_eq!(w2.state_bumpers(4), (false, false));
    assert_eq!(w2.model_reward(3, 4), 1.0, "forward into 'obstacle far'");
    let w3 = Task::load("wander3").unwrap();
    assert_eq!(w3.state_bumpers(14), (false, true));
    assert_eq!(w3.model_reward(4, 12), 0.1, "one wheel forward");
    assert_eq!(w3.model_reward(8, 12), 0.0, "backward");
}

/// Wrong input in a task file is refused
/// with the range or the accepted forms, at file:line:column.
#[test]
fn out_of_range_and_ill_formed_task_files_are_refused() {
    let base = wander1_text();
    let refused = |from: &str, to: &str, want: &[&str]| {
        assert!(base.contains(from), "{from}");
        let text = base.replacen(from, to, 1);
        let e = load_error(&text);
        for w in want {
            assert!(e.contains(w), "{to}: {e}");
        }
        assert!(e.starts_with("test.toml:"), "{e}");
    };
    refused(
        "step_ms = 250",
        "step_ms = 100000",
        &["10 … 10000", "100000"],
    );
    refused(
        "step_ms = 250",
        "step_ms = 9223372036854775807",
        &["10 … 10000"],
    );
    refused("step_ms = 250", "step_ms = 5", &["10 … 10000"]);
    refused("steps = 2000", "steps = 0", &["1 … 100000000"]);
    refused(
        "alpha = 0.02",
        "alpha = \"fast\"",
        &["a number (e.g. 0.02)", "{ start, factor, min }"],
    );
    refused(
        "alpha = 0.02",
        "alpha = { start = 0.5, factor = 0.99, min = 0.01, minimum = 0.1 }",
        &["unknown key `minimum`"],
    );
    refused(
        "exploration = { strategy = \"epsilon-greedy\", epsilon = 0.3 }",
        "exploration = { strategy = \"greedy\", epsilon = 0.3 }",
        &["\"greedy\" does not use `epsilon`"],
    );
    refused(
        "policy = [[4], [3], [2], [2, 3]]",
        "policy = [[4], [3], [2]]",
        &["optimal.policy needs one entry per state (4), got 3"],
    );
    let w3 = configs::find(ConfigKind::Top, "wander3").unwrap().text;
    let from = "policy = [2, 7, 6, 9, 4, 3, 7, 1, 4, 6, 7, 1, 4, 8, 7, 6]";
    assert!(w3.contains(from));
    let e = load_error(&w3.replacen(from, "policy = [4, 4]", 1));
    assert!(
        e.contains("reference.policy needs one action per state (16), got 2"),
        "{e}"
    );
    // A well-formed schedule table still loads.
    let ok = base.replacen(
        "alpha = 0.02",
        "alpha = { start = 0.5, half_life = 100.0, min = 0.01 }",
        1,
    );
    Task::from_source(&src(&ok)).unwrap();
}

#[test]
fn too_many_states_times_actions_is_refused_before_allocating() {
    let mut text = wander1_text();
    let mut extra = String::new();
    for i in 0..70 {
        extra.push_str(&format!(
            "\n[[actions]]\nname = \"a{i}\"\nleft = 10\nright = 10\n"
        ));
    }
    text = text.replacen("[reward]", &format!("{extra}\n[reward]"), 1);
    let e = load_error(&text);
    assert!(e.contains("at most 64"), "{e}");
}

/// wander-1 with `[states] previous_action = true`.
fn wander1_after_previous() -> Task {
    let text = Task::load("wander1")
        .unwrap()
        .source_text()
        .replace("[states]\n", "[states]\nprevious_action = true\n");
    Task::from_source(&ConfigSource {
        origin: "test".into(),
        path: None,
        text,
    })
    .unwrap()
}

#[test]
fn previous_action_multiplies_the_states_by_the_actions() {
    let t = wander1_after_previous();
    assert!(t.has_previous_action());
    assert_eq!((t.n_states(), t.n_actions()), (16, 4));
    assert_eq!(t.state_name(0), "no contact, after stop");
    assert_eq!(t.state_name(7), "left bumper, after forward");
    assert_eq!(t.rest_action(), 0);
    // Row = sensor state · actions + previous action.
    assert_eq!(t.state(&sensors(true, false, 255), 3), 7);
    assert_eq!(t.state(&sensors(false, false, 255), 9), 3, "clamped");
    assert_eq!(t.state_bumpers(7), (true, false));
    // The plain task ignores the previous action.
    let plain = Task::load("wander1").unwrap();
    assert_eq!(plain.state(&sensors(true, false, 255), 3), 1);
    // A Q-table of one does not fit the other.
    assert!(plain.diff(&t).is_err());
}

#[test]
fn previous_action_policies_are_judged_in_closed_loop() {
    let t = wander1_after_previous();
    // Table 3.3 everywhere (s4 turning right): optimal.
    let thesis: Vec<usize> = (0..16).map(|s| [3, 2, 1, 2][s / 4]).collect();
    assert_eq!(t.is_optimal(&thesis), Some(true));
    // After an action it takes, a wrong choice counts: "no contact, after forward" → stop.
    let mut used = thesis.clone();
    used[3] = 0;
    assert_eq!(t.is_optimal(&used), Some(false));
    // From rest ("after stop") the policy must be right too.
    let mut from_rest = thesis;
    from_rest[4] = 1; // "left bumper, after stop" → left turn
    assert_eq!(t.is_optimal(&from_rest), Some(false));
}

#[test]
fn states_behind_an_action_the_policy_never_takes_do_not_count() {
    // Two sensor states, three actions, rest = action 0; action 1 is optimal everywhere.
    let set = OptimalSet::new(vec![vec![1], vec![1]]).after_previous(AfterPrevious {
        actions: 3,
        rest: 0,
    });
    assert_eq!(set.n_states(), 6);
    // Rows: sensor state · 3 + previous. After rest (0) and after 1 it must choose 1; what
    // it would do after 2 (rows 2 and 5) never happens.
    assert!(set.contains(&[1, 1, 0, 1, 1, 2]));
    assert!(!set.contains(&[1, 0, 0, 1, 1, 2]), "after its own action 1");
    assert!(!set.contains(&[1, 1, 0, 2, 1, 2]), "from rest");
    assert!(!set.contains(&[1, 1, 0]), "wrong length");
}
