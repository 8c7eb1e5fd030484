#![allow(clippy::unwrap_used)]
//! Reproductions of the thesis's simulation results (issue 5): Table 3.5 (frequentist model,
//! α 0.02, γ 0.9), Table 4.4 (Q limits with R = 1), §4.2.2 (f64 vs fixed:10000 precision,
//! fixed:100000 overflow) and the best cells of the α/γ study (§3.4.3).

use nxt_learn::learn::{Agent, Arithmetic, LearningParams, Schedule};
use nxt_learn::model::{replay_history, run_episode, ModelKind, ModelReward, OfflineModel};
use nxt_learn::sweep::{self, SweepSpec};
use nxt_learn::task::Task;

fn wander1() -> (Task, OfflineModel) {
    let task = Task::load("wander1").unwrap();
    let model = OfflineModel::load(&ModelKind::Frequentist).unwrap();
    (task, model)
}

fn spec(task: &Task, alphas: Vec<f64>, gammas: Vec<f64>, experiments: u32, seed: u64) -> SweepSpec {
    SweepSpec {
        task: task.name().into(),
        model: "frequentist".into(),
        alphas,
        gammas,
        experiments,
        steps: 2000,
        seed,
        arithmetic: Arithmetic::F64,
        base: task.learning().clone(),
    }
}

/// Table 3.5: 40/40 successes, mean 260 steps. Over 1000 seeded experiments we require at least
/// 95 % success and a mean step learned within 200..=340 (the thesis's 260 ± ~30 %; its own
/// figure is a mean of only 40 runs).
#[test]
fn table_3_5_frequentist_success_and_mean_step() {
    let (task, model) = wander1();
    let s = spec(&task, vec![0.02], vec![0.9], 1000, 2013);
    let r = sweep::run(&s, &model, task.optimal().unwrap(), None, &|| {});
    let c = &r.cells[0];
    let mean = c.mean_step.unwrap();
    eprintln!(
        "table 3.5: successes {}/{}, mean step {:.1} ± {:.1} (sem), median {:?}, sd {:?}",
        c.successes,
        c.experiments,
        mean,
        c.sem_step.unwrap(),
        c.median_step,
        c.sd_step
    );
    assert!(c.successes >= 950, "success {}/1000", c.successes);
    assert!((200.0..=340.0).contains(&mean), "mean step learned {mean}");
}

/// Table 4.4: with R = 1 at every step Q converges to R / (1 − γ), whatever α.
#[test]
fn table_4_4_q_limit_is_r_over_one_minus_gamma() {
    let model = OfflineModel::load(&ModelKind::Frequentist)
        .unwrap()
        .with_reward(ModelReward::Constant(1.0));
    for gamma in [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99] {
        let p = LearningParams {
            alpha: Schedule::Constant(0.2),
            gamma,
            ..LearningParams::thesis()
        };
        let r = run_episode(&model, &p, None, 30_000, 4, None);
        let qmax = r.q.iter().flatten().copied().fold(f64::MIN, f64::max);
        let limit = 1.0 / (1.0 - gamma);
        assert!(
            (qmax - limit).abs() / limit < 0.01,
            "gamma {gamma}: Qmax {qmax} vs {limit}"
        );
    }
}

/// §4.2.2: one fixed history through f64 and through fixed:10000 gives the same step learned
/// and Q within a few hundredths (thesis: largest difference −0.026).
#[test]
fn precision_fixed_10000_matches_f64_on_one_history() {
    let (task, model) = wander1();
    let p = task.learning().clone();
    let opt = task.optimal().unwrap();
    let mut history = Vec::new();
    let reference = run_episode(&model, &p, Some(opt), 2000, 298, Some(&mut history));
    let f = replay_history(4, 4, &history, &ModelReward::Wander1, &p, Some(opt));
    assert_eq!(
        f, reference,
        "replaying the history in f64 reproduces the run"
    );
    let fixed = LearningParams {
        arithmetic: Arithmetic::Fixed { fp: 10000 },
        ..p
    };
    let x = replay_history(4, 4, &history, &ModelReward::Wander1, &fixed, Some(opt));
    let max_diff =
        f.q.iter()
            .flatten()
            .zip(x.q.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
    eprintln!(
        "precision: step learned f64 {:?} fixed {:?}, max |dQ| {max_diff:.5}",
        f.step_learned, x.step_learned
    );
    assert!(f.step_learned.is_some());
    assert_eq!(f.step_learned, x.step_learned);
    assert!(max_diff > 0.0 && max_diff < 0.06, "max |dQ| {max_diff}");
    assert_eq!(x.overflows, 0);
}

/// §4.2.1: FP = 100000 cannot hold Q ≈ 10 at γ 0.9 with R = 1 (98000 · Q·FP > 2³¹), while
/// FP = 10000 can.
#[test]
fn fixed_100000_overflows_at_gamma_0_9() {
    let fixed = |fp| LearningParams {
        arithmetic: Arithmetic::Fixed { fp },
        ..LearningParams::thesis()
    };
    let run = |fp| {
        let mut a = Agent::new(1, 1, &fixed(fp), 0);
        for _ in 0..30_000 {
            a.learn(0, 0, 1.0, 0);
        }
        a
    };
    let ok = run(10_000);
    assert_eq!(ok.overflows(), 0);
    assert!((ok.q()[0][0] - 10.0).abs() < 0.1, "{}", ok.q()[0][0]);
    let bad = run(100_000);
    assert!(bad.overflows() > 0);
    assert!(
        (bad.q()[0][0] - 10.0).abs() > 1.0,
        "overflowed Q {}",
        bad.q()[0][0]
    );
}

/// §3.4.3: the two best cells of the frequentist study are α 0.02 with γ 0.8 and 0.9 (the
/// thesis's "two well-distinguished minima").
#[test]
fn best_cells_are_alpha_0_02_gamma_0_8_to_0_9() {
    let (task, model) = wander1();
    let s = spec(
        &task,
        vec![0.01, 0.02, 0.05, 0.1, 0.2, 0.4],
        vec![0.0, 0.2, 0.4, 0.6, 0.8, 0.9],
        200,
        7,
    );
    let r = sweep::run(&s, &model, task.optimal().unwrap(), None, &|| {});
    eprint!("{}", sweep::output::to_csv(&r));
    let best = r.best_cells(2);
    for c in &best {
        eprintln!(
            "best: alpha {} gamma {} successes {}/{} mean {:?} thesis-mean {:.0}",
            c.alpha, c.gamma, c.successes, c.experiments, c.mean_step, c.mean_step_thesis
        );
    }
    let mut cells: Vec<(f64, f64)> = best.iter().map(|c| (c.alpha, c.gamma)).collect();
    cells.sort_by(|a, b| a.1.total_cmp(&b.1));
    assert_eq!(cells, vec![(0.02, 0.8), (0.02, 0.9)]);
}
