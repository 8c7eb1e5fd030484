#![allow(clippy::unwrap_used)]
//! Property tests: task parsing never panics on damaged files and always says where; the agent
//! never panics and keeps its invariants on arbitrary experience, in f64 and fixed point.

use nxt_learn::configs::ConfigSource;
use nxt_learn::learn::{Agent, Arithmetic, LearningParams};
use nxt_learn::task::Task;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn wander1() -> String {
    nxt_learn::configs::find(nxt_learn::configs::ConfigKind::Top, "wander1")
        .unwrap()
        .text
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, rng_seed: RngSeed::Fixed(0x1ea2), ..ProptestConfig::default() })]

    /// Cut the file anywhere and splice in junk: either it still loads or the error names
    /// `origin:line:column`.
    #[test]
    fn damaged_task_files_fail_with_a_position(cut in 0usize..2000, junk in "[ -~\n]{0,12}") {
        let text = wander1();
        let cut = cut.min(text.len());
        let cut = (0..=cut).rev().find(|i| text.is_char_boundary(*i)).unwrap_or(0);
        let damaged = format!("{}{}{}", &text[..cut], junk, &text[cut..]);
        let src = ConfigSource { origin: "t.toml".into(), path: None, text: damaged };
        if let Err(e) = Task::from_source(&src) {
            let msg = e.to_string();
            let mut parts = msg.splitn(4, ':');
            prop_assert_eq!(parts.next(), Some("t.toml"));
            prop_assert!(parts.next().unwrap_or("").parse::<usize>().is_ok(), "{}", msg);
            prop_assert!(parts.next().unwrap_or("").parse::<usize>().is_ok(), "{}", msg);
        }
    }

    /// Any experience: the policy is the first argmax of each visited row, counts add up.
    #[test]
    fn agent_invariants_hold(steps in prop::collection::vec((0usize..5, 0usize..4, -2.0f64..2.0, 0usize..5), 1..200), fixed in any::<bool>()) {
        let p = LearningParams {
            arithmetic: if fixed { Arithmetic::Fixed { fp: 10000 } } else { Arithmetic::F64 },
            ..LearningParams::thesis()
        };
        let mut a = Agent::new(5, 4, &p, 1);
        for &(s, act, r, sp) in &steps {
            let _ = a.select_action(s);
            a.learn(s, act, r, sp);
        }
        prop_assert_eq!(a.steps(), steps.len() as u64);
        let total: u64 = a.visits().iter().flatten().sum();
        prop_assert_eq!(total, steps.len() as u64);
        let q = a.q();
        for (s, row) in q.iter().enumerate() {
            let best = a.policy()[s];
            prop_assert!(row.iter().all(|x| *x <= row[best]));
            prop_assert!(row[..best].iter().all(|x| *x < row[best]), "lowest index wins ties");
        }
        prop_assert_eq!(a.overflows(), 0);
    }
}
