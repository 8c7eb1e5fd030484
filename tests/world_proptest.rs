#![allow(clippy::unwrap_used)]
//! Property: whatever the motors do, the robot stays inside the arena, never overlaps a wall and
//! its pose stays finite.

use nxt_learn::robot::RobotConfig;
use nxt_learn::sim::world::World;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, rng_seed: RngSeed::Fixed(0x3031), ..ProptestConfig::default() })]

    #[test]
    fn random_driving_stays_inside(
        world in prop::sample::select(vec!["scenario-a", "scenario-b", "scenario-c", "open"]),
        seed in any::<u64>(),
        plan in prop::collection::vec((any::<i8>(), any::<i8>(), any::<bool>(), 1u32..400), 1..12),
    ) {
        let mut w = World::load(world, RobotConfig::default_thesis(), seed).unwrap();
        let outline: Vec<[f64; 2]> = w.arena().boundary.clone();
        for (right, left, brake, ms) in plan {
            for _ in 0..ms {
                w.step(0.001, [0, right, left], [brake; 3], 8000);
            }
            let p = w.pose();
            prop_assert!(p.is_finite());
            prop_assert!(!w.body_overlaps_wall(), "overlap at {:?}", p);
            prop_assert!(inside(&outline, p.x_cm, p.y_cm), "escaped to {:?}", p);
            let _ = w.sonar_ping(w.robot().ports.sonar);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: RngSeed::Fixed(0x3048), ..ProptestConfig::default() })]

    /// Even a robot dropped anywhere, into walls included, stays finite and inside.
    #[test]
    fn any_placement_stays_finite_and_inside(
        x in -50.0f64..300.0, y in -50.0f64..200.0, h in -10.0f64..10.0,
        right in any::<i8>(), left in any::<i8>(), seed in any::<u64>(),
    ) {
        let mut w = World::load("scenario-c", RobotConfig::default_thesis(), seed).unwrap();
        let outline: Vec<[f64; 2]> = w.arena().boundary.clone();
        w.set_pose(nxt_learn::sim::world::Pose::new(x, y, h));
        for _ in 0..500 {
            w.step(0.001, [0, right, left], [true; 3], 8000);
        }
        let p = w.pose();
        prop_assert!(p.is_finite());
        prop_assert!(inside(&outline, p.x_cm, p.y_cm), "escaped to {:?}", p);
    }

    /// The same seed and inputs give bit-identical poses and sonar readings.
    #[test]
    fn same_seed_same_run(seed in any::<u64>(), plan in prop::collection::vec((any::<i8>(), any::<i8>()), 1..6)) {
        let go = || {
            let mut w = World::load("scenario-b", RobotConfig::default_thesis(), seed).unwrap();
            let mut out = Vec::new();
            for &(r, l) in &plan {
                for _ in 0..250 {
                    w.step(0.001, [0, r, l], [true; 3], 8000);
                }
                out.push((w.pose().to_array().map(f64::to_bits), w.sonar_ping(3)));
            }
            out
        };
        prop_assert_eq!(go(), go());
    }
}

fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut inside = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a[1] > y) != (b[1] > y) && x < a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
            inside = !inside;
        }
    }
    inside
}
