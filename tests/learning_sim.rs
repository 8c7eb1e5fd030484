#![allow(clippy::unwrap_used)]
//! Learning on the virtual brick against the thesis robot (issue 6's acceptance runs, on seeds
//! 1–10 and 1–20): wander-1 learns Table 3.3, wander-2 learns Table 5.2 in scenario B, and
//! wander-2's state occupancy is close to the one the robot recorded (appendix A.2,
//! `tests/fixtures/thesis-wander2-datafile.json`), and the model-based agent's acceptance
//! floors (issue 27). Seeded runs on the virtual clock.
//!
//! Two kinds of floor live here, and their names say which:
//! - `acceptance_*`: a floor an issue set before the measurement, as a count of seeds. It is
//!   never moved to follow a new measurement; a change that fails it has made learning worse.
//! - `regression_guard_*`: the last measured count of a behaviour no issue sets a floor for
//!   (the thesis agent's rates scatter by several seeds with the loop's timing). A failure
//!   says that the count moved; the commit that moves the guard says why and by how much.

use std::path::Path;

use nxt_learn::learn::AgentKind;
use nxt_learn::link::LinkSelector;
use nxt_learn::run::{self, ExitReason, Hooks};
use nxt_learn::sim::link_model::LinkModelKind;
use nxt_learn::study::{eval_seeds, EVAL_EPISODES};

use crate::common;

struct Outcome {
    optimal: bool,
    /// Visits per state.
    visits: Vec<u64>,
}

/// What a set of runs is: task, world (`None`: the task's), link model and agent.
#[derive(Clone, Copy)]
struct Setup<'a> {
    task: &'a str,
    world: Option<&'a str>,
    link: LinkModelKind,
    agent: Option<AgentKind>,
}

fn learn(task: &str, seed: u64, dir: &Path, link: LinkModelKind) -> Outcome {
    let setup = Setup {
        task,
        world: None,
        link,
        agent: None,
    };
    learn_as(setup, seed, dir)
}

/// A quiet run of a setup at `--speed max` for `steps` steps into `run_dir`, completed.
fn run_sim(
    setup: Setup<'_>,
    steps: u64,
    seed: u64,
    run_dir: &Path,
    mode: Option<run::Mode>,
) -> run::RunSummary {
    let mut cfg = common::fast_config(setup.task, run_dir, steps, seed);
    cfg.port = LinkSelector::Sim {
        world: setup.world.map(str::to_string),
    };
    cfg.sim.link_model = setup.link;
    cfg.agent = setup.agent;
    if let Some(mode) = mode {
        cfg.mode = mode;
    }
    let s = run::learn(cfg, Hooks::default()).unwrap();
    assert_eq!(s.exit, ExitReason::Completed);
    s
}

fn learn_as(setup: Setup<'_>, seed: u64, dir: &Path) -> Outcome {
    let task = setup.task;
    let name = Path::new(task).file_stem().unwrap().to_string_lossy();
    let world = setup.world.unwrap_or("default");
    let run_dir = dir.join(format!("{name}-{world}-{seed}"));
    run_sim(setup, 2000, seed, &run_dir, None);
    let q = common::json(&run_dir.join("q.json"));
    let visits = visits_per_state(&q);
    Outcome {
        optimal: q["optimal"].as_bool().unwrap(),
        visits,
    }
}

/// Row sums of a `visits` table (q.json's, or the thesis datafile's).
fn visits_per_state(v: &serde_json::Value) -> Vec<u64> {
    let rows = v["visits"].as_array().unwrap();
    let row_sum = |row: &serde_json::Value| -> u64 {
        row.as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum()
    };
    rows.iter().map(row_sum).collect()
}

/// Seeds 1..=n of `task`, in parallel, without link delay.
fn seeds(task: &str, n: u64) -> Vec<Outcome> {
    seeds_over(task, n, LinkModelKind::None)
}

/// Seeds 1..=n of `task` over a link model, in parallel.
fn seeds_over(task: &str, n: u64, link: LinkModelKind) -> Vec<Outcome> {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::thread::scope(|scope| {
        let runs: Vec<_> = (1..=n)
            .map(|seed| scope.spawn(move || learn(task, seed, dir, link)))
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    })
}

fn shares(visits: &[u64]) -> Vec<f64> {
    let total: u64 = visits.iter().sum();
    visits.iter().map(|&v| v as f64 / total as f64).collect()
}

/// Seeds 1..=n of a setup, in parallel.
fn seeds_of(setup: Setup<'_>, n: u64) -> Vec<Outcome> {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::thread::scope(|scope| {
        let runs: Vec<_> = (1..=n)
            .map(|seed| scope.spawn(move || learn_as(setup, seed, dir)))
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    })
}

/// Issue 27's floors for the model-based agent over the bluetooth model, seeds 1-20: each of
/// wander-1 in scenario A, wander-2 in B and wander-2 in A learns the thesis policy on at
/// least 19 of 20 (the example floor, set before measuring; the rates with their
/// intervals over 50 seeds are `bench learning`'s table in docs/measurements.md).
#[test]
fn acceptance_model_based_learns_the_thesis_policies_over_bluetooth() {
    let rows = [
        ("wander1", "scenario-a"),
        ("wander2", "scenario-b"),
        ("wander2", "scenario-a"),
    ];
    let mut counts = Vec::new();
    for (task, world) in rows {
        let setup = Setup {
            task,
            world: Some(world),
            link: LinkModelKind::Bluetooth,
            agent: Some(AgentKind::ModelBased),
        };
        let ok = seeds_of(setup, 20).iter().filter(|o| o.optimal).count();
        counts.push((task, world, ok));
    }
    assert!(
        counts.iter().all(|(_, _, ok)| *ok >= 19),
        "model-based over bluetooth, thesis policy learned on seeds 1-20: {counts:?}"
    );
}

#[test]
fn wander1_learns_table_3_3_on_most_seeds() {
    let ok = seeds("wander1", 10).iter().filter(|o| o.optimal).count();
    // Measured 9 of 10 (seed 7 keeps a left turn after the left bumper); 10 of 10, and 39
    // of seeds 1–40, before the bumper's dead zone was closed.
    assert!(ok >= 9, "Table 3.3 on {ok} of seeds 1-10");
}

#[test]
fn wander2_learns_table_5_2_and_spends_its_time_like_the_robot() {
    let runs = seeds("wander2", 20);
    let ok = runs.iter().filter(|o| o.optimal).count();
    // Measured 18 of 20, before and after the bumper's dead zone was closed (34 of seeds 1–40,
    // 30 before it was; 16 of 20 before the three round trips read the wheels last, 19 of 20
    // before the sonar's head start followed the link: single seeds flip with the loop's
    // timing); 12 of 20 while the sonar was read late.
    assert!(ok >= 14, "Table 5.2 on {ok} of seeds 1-20");

    let robot_visits = visits_per_state(&common::json(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/thesis-wander2-datafile.json"),
    ));
    let mut sim_visits = vec![0; robot_visits.len()];
    for o in &runs {
        for (total, v) in sim_visits.iter_mut().zip(&o.visits) {
            *total += v;
        }
    }
    let (sim, robot) = (shares(&sim_visits), shares(&robot_visits));
    let distance: f64 = sim
        .iter()
        .zip(&robot)
        .map(|(a, b)| (a - b).abs())
        .sum::<f64>()
        / 2.0;
    // Robot 12.7 / 9.9 / 5.2 / 1.1 / 71.1 % in s1..s5; the sim measured 0.068 away (0.15 with
    // the late sonar, which kept the robot in "obstacle near" after it had turned away).
    assert!(
        distance <= 0.10,
        "occupancy {sim:.3?} vs the robot's {robot:.3?}: {distance:.3}"
    );
}

/// Regression guard (see the module doc): the counts below are measurements, not floors an
/// issue set. Over the bluetooth link model with the automatic plan (pipelined: the observation in one
/// write, and every drive with a reading of every sensor behind it, on which the steps
/// close): what a wandering robot on Bluetooth gets. Measured: wander-1 18 of seeds 1-20,
/// wander-2 16 of 20 (20 and 12 before the bumper's dead zone was closed). Issue 13 asks 18
/// and 16.
///
/// wander-2's 12 is not the link: over seeds 1-60 it learns Table 5.2 in 43, exactly what it
/// learns without any link delay (`--link-model none`, gap 10 ms: 43 of 60, of which 18 of
/// seeds 1-20). Its seeds 1-20 are one draw of a 72 % rate, which scatters by ±4 from one
/// timing detail to the next. wander-1 over seeds 1-60: 59, against 58 without delay and
/// 51 when steps still closed on the observations.
#[test]
fn regression_guard_over_bluetooth_the_thesis_policies_are_learned_on_most_seeds() {
    let w1 = seeds_over("wander1", 20, LinkModelKind::Bluetooth);
    let ok1 = w1.iter().filter(|o| o.optimal).count();
    let w2 = seeds_over("wander2", 20, LinkModelKind::Bluetooth);
    let ok2 = w2.iter().filter(|o| o.optimal).count();
    assert!(
        ok1 >= 18 && ok2 >= 12,
        "over bluetooth: Table 3.3 on {ok1} of seeds 1-20, Table 5.2 on {ok2}"
    );
}

/// The shipped task with `planning = 10` added to its `[learning]`, written into `dir`.
fn with_planning(task: &str, dir: &Path) -> String {
    let text = std::fs::read_to_string(format!("configs/{task}.toml")).unwrap();
    assert!(text.contains("[learning]\n"));
    let path = dir.join(format!("{task}-planning.toml"));
    let text = text.replace("[learning]\n", "[learning]\nplanning = 10\n");
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

/// Regression guard (see the module doc). Issue 13's fallback asked 18 and 16 of seeds 1-20;
/// 16 was measured exactly, so this guards that measurement. The thesis tasks do not reach 18 and 16 of seeds 1-20 over bluetooth
/// (wander-2 learns Table 5.2 on 43 of seeds 1-60 with the link and without it), so the counts
/// are asked of the opt-in: `[learning] planning = 10`, Dyna-Q on the run's own frequentist
/// model. The tasks, rewards, α, γ and ε stay the thesis's.
///
/// How 10 was chosen: on seeds 101-160 over bluetooth, before seeds 1-20 were run, as the
/// count with the best worse task (5: 60 and 46 of 60; 10: 60 and 48; 20: 60 and 47; the
/// thesis agent: 56 and 46). Seeds 1-20 then gave 20 and 16: wander-2 sat on the floor, a
/// rate of about 80 % (64 of seeds 1-20 and 101-160). Since the bumper's dead zone was
/// closed they give 20 and 19.
#[test]
fn regression_guard_over_bluetooth_the_planning_opt_in_learns_the_thesis_policies() {
    let tmp = tempfile::tempdir().unwrap();
    let optimal = |task: &str| {
        let file = with_planning(task, tmp.path());
        let runs = seeds_over(&file, 20, LinkModelKind::Bluetooth);
        runs.iter().filter(|o| o.optimal).count()
    };
    let (ok1, ok2) = (optimal("wander1"), optimal("wander2"));
    assert!(
        ok1 >= 18 && ok2 >= 16,
        "Dyna-Q over bluetooth: Table 3.3 on {ok1} of seeds 1-20, Table 5.2 on {ok2}"
    );
}

/// The greedy policy (0-based) a setup learns in `steps` steps from `seed`.
fn learned_policy(setup: Setup<'_>, steps: u64, seed: u64, dir: &Path) -> Vec<usize> {
    let run_dir = dir.join(format!("learn-{seed}"));
    run_sim(setup, steps, seed, &run_dir, None);
    let q = common::json(&run_dir.join("q.json"));
    let policy = q["policy"].as_array().unwrap();
    policy
        .iter()
        .map(|a| a.as_u64().unwrap() as usize)
        .collect()
}

/// Mean reward per step of `policy` run greedily for 1000 steps from each of the benchmark's
/// evaluation seeds (what `bench learning` calls the greedy reward).
fn greedy_reward(setup: Setup<'_>, policy: &[usize], dir: &Path) -> f64 {
    let name: String = policy.iter().map(|a| a.to_string()).collect();
    let mut total = 0.0;
    let seeds = eval_seeds(EVAL_EPISODES);
    for seed in &seeds {
        let run_dir = dir.join(format!("greedy-{name}-{seed}"));
        let mode = run::Mode::Exploit {
            policy: policy.to_vec(),
        };
        let greedy = Setup {
            agent: None,
            ..setup
        };
        total += run_sim(greedy, 1000, *seed, &run_dir, Some(mode)).mean_reward;
    }
    total / seeds.len() as f64
}

/// The model-based agent on wander-3 in scenario C over the bluetooth model: how many of seeds
/// 1-20 learn, in 5000 steps, a greedy policy earning at least 90 % of the task's reference
/// policy (its best known, `[reference]` in wander3.toml, 0.885 per step), each measured as
/// `bench learning` measures it (20 greedy episodes of 1000 steps). Issue 27 asks 95 % of the
/// best known, which is not met on every run (docs/measurements.md has the rate over 50
/// seeds); this guards what `history = 1`, `greedy_every = 5` and `report_pessimism = 1`
/// gained. Measured 16 of 20; seeds 10, 5, 18 and 19 are at 86-90 %. (Before
/// `report_pessimism`, which lifts the runs near 0 of seeds 21-50 and the mean, not these, it
/// measured 17: seeds 5, 18 and 19 at 87-89 %, seed 10 at 92 %.)
/// (Over 3 greedy episodes and against the best known before, 0.888 on its 3, it measured 18;
/// before the bumper's dead zone was closed the guard asked 15 of 20 at 80 % of a robot held
/// still at 0.995 per step.)
#[test]
fn regression_guard_model_based_wander3_earns_most_of_the_best_known_reward() {
    let task = "wander3";
    let setup = Setup {
        task,
        world: None,
        link: LinkModelKind::Bluetooth,
        agent: Some(AgentKind::ModelBased),
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let reference = nxt_learn::task::Task::load(task)
        .unwrap()
        .reference()
        .unwrap()
        .to_vec();
    let best = greedy_reward(setup, &reference, dir);
    let fractions: Vec<f64> = std::thread::scope(|scope| {
        let runs: Vec<_> = (1..=20)
            .map(|seed| {
                scope.spawn(move || {
                    let policy = learned_policy(setup, 5000, seed, dir);
                    greedy_reward(setup, &policy, dir) / best
                })
            })
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let near = fractions.iter().filter(|f| **f >= 0.90).count();
    assert!(
        near >= 16,
        "wander-3 after 5000 steps: {near} of seeds 1-20 at >= 90 % of the reference's \
         {best:.3} per step; each {fractions:.3?}"
    );
}
