#![allow(clippy::unwrap_used)]
//! The 2D world as the firmware emulation sees it: sonar against walls, driving into a wall
//! until the bumpers press and the wheels slip, drift, braking, battery, robustness.

use nxt_learn::robot::RobotConfig;
use nxt_learn::sim::world::{Pose, World};

const DT: f64 = 0.001;
/// The virtual brick's fresh battery, the thesis's "full battery".
const FULL_MV: u16 = 8400;

fn world(name: &str, seed: u64) -> World {
    World::load(name, RobotConfig::default_thesis(), seed).unwrap()
}

/// PWM on the two wheels (B = right, C = left), port A idle.
fn drive(right: i8, left: i8) -> [i8; 3] {
    [0, right, left]
}

fn run(w: &mut World, steps: usize, pwm: [i8; 3], brake: bool, mv: u16) -> [f64; 3] {
    let mut total = [0.0; 3];
    for _ in 0..steps {
        let d = w.step(DT, pwm, [brake; 3], mv);
        for k in 0..3 {
            total[k] += d[k];
        }
    }
    total
}

#[test]
fn sonar_sees_the_wall_then_bumpers_press_and_wheels_slip() {
    let mut w = world("scenario-a", 1);
    let r = w.robot().clone();
    let sonar_port = r.ports.sonar;
    // Facing the top wall (y = 70) from the middle of the square.
    w.set_pose(Pose::new(35.0, 30.0, 90f64.to_radians()));
    let geometric = 70.0 - (30.0 + r.geometry.sonar_forward_cm);
    let truth = w.sonar_true_cm().unwrap();
    assert!((truth - geometric).abs() < 1e-6, "{truth} vs {geometric}");
    let mut echoes = 0;
    for _ in 0..200 {
        let v = w.sonar_ping(sonar_port).unwrap();
        if v != 255 {
            echoes += 1;
            assert!(
                (f64::from(v) - geometric).abs() <= r.sonar.noise_cm + 0.5,
                "{v} vs {geometric}"
            );
        }
    }
    assert!(echoes > 180, "only {echoes} of 200 echoes");

    // Drive forward until both bumper contacts press.
    let mut steps = 0;
    while w.bumpers() != (true, true) {
        w.step(DT, drive(75, 75), [true; 3], FULL_MV);
        steps += 1;
        assert!(steps < 10_000, "never reached the wall: {:?}", w.pose());
    }
    let front = w.pose().y_cm + r.geometry.bumper_front_cm;
    assert!((front - 70.0).abs() < 0.5, "bumper front at {front}");
    assert_eq!(w.analog_raw(r.ports.left_bumper), 183);
    assert_eq!(w.analog_raw(r.ports.right_bumper), 183);

    // The first corner to touch swings the body square against the wall; let it settle, then
    // keep pushing for half a second: the wheels turn, the body does not move.
    run(&mut w, 200, drive(75, 75), true, FULL_MV);
    let before = w.pose();
    let turned = run(&mut w, 500, drive(75, 75), true, FULL_MV);
    let after = w.pose();
    assert!(w.body_blocked());
    assert!(
        turned[1] > 100.0 && turned[2] > 100.0,
        "wheels turned {turned:?}"
    );
    assert_eq!(turned[0], 0.0, "no motor on output A");
    let moved = (after.x_cm - before.x_cm).hypot(after.y_cm - before.y_cm);
    assert!(moved < 0.01, "body moved {moved} cm while blocked");
    assert_eq!(w.bumpers(), (true, true));
    assert!(
        after.y_cm + r.geometry.bumper_front_cm <= 70.0 + 1e-6,
        "penetrated the wall"
    );
    // The sonar now sees the wall 13 cm ahead.
    let near = w.sonar_true_cm().unwrap();
    assert!((near - 13.0).abs() < 0.6, "{near}");
}

/// From where the robot stands the sonar has no echo: no true distance, and fifty pings all
/// read 255.
fn assert_no_echo(w: &mut World) {
    let port = w.robot().ports.sonar;
    assert_eq!(w.sonar_true_cm(), None);
    for i in 0..50 {
        assert_eq!(w.sonar_ping(port), Some(255), "ping {i}");
    }
}

#[test]
fn grazed_wall_returns_no_echo() {
    let mut w = world("open", 3);
    // 50 cm below the top wall (y = 400), facing 30° off the wall: grazed, below 42°.
    w.set_pose(Pose::new(200.0, 350.0, 30f64.to_radians()));
    assert_no_echo(&mut w);
    // Steeper than 42° (here 60°): an echo from the ray nearest the perpendicular.
    w.set_pose(Pose::new(200.0, 350.0, 60f64.to_radians()));
    let d = w.sonar_true_cm().unwrap();
    let sonar_y = 350.0 + w.robot().geometry.sonar_forward_cm * 60f64.to_radians().sin();
    let steepest = (60.0f64 + w.robot().sonar.half_angle_deg)
        .to_radians()
        .sin();
    assert!((d - (400.0 - sonar_y) / steepest).abs() < 0.5, "{d}");
}

#[test]
fn wall_beyond_range_returns_no_echo() {
    let mut w = world("open", 4);
    // Facing up from the start: the nearest wall is about 159 cm away, beyond 147.
    w.set_pose(Pose::new(200.0, 120.0, 90f64.to_radians()));
    assert_no_echo(&mut w);
    // 100 cm away it is seen.
    w.set_pose(Pose::new(170.0, 179.0, 90f64.to_radians()));
    assert!(w.sonar_true_cm().is_some());
}

#[test]
fn same_seed_same_sonar_sequence() {
    let pings = |seed| {
        let mut w = world("scenario-b", seed);
        let port = w.robot().ports.sonar;
        (0..300)
            .map(|i| {
                w.step(DT, drive(50, 40), [true; 3], FULL_MV);
                if i % 30 == 0 {
                    w.sonar_ping(port).unwrap()
                } else {
                    0
                }
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(pings(7), pings(7));
    // The seed is what makes them equal: another seed gives another sequence.
    assert_ne!(pings(7), pings(8));
    let many = |seed| {
        let mut w = world("scenario-a", seed);
        let port = w.robot().ports.sonar;
        (0..100)
            .map(|_| w.sonar_ping(port).unwrap())
            .collect::<Vec<_>>()
    };
    assert_eq!(many(11), many(11));
    assert_ne!(many(11), many(12));
}

#[test]
fn forward_drifts_right_and_more_on_a_low_battery() {
    let turn = |mv| {
        let mut w = world("open", 0);
        let start = w.pose();
        run(&mut w, 2000, drive(75, 75), true, mv);
        let end = w.pose();
        assert!(end.y_cm > start.y_cm + 30.0, "went forward: {end:?}");
        assert!(end.x_cm > start.x_cm, "drifted right: {end:?}");
        // Curvature: heading lost per centimetre driven.
        let driven = (end.x_cm - start.x_cm).hypot(end.y_cm - start.y_cm);
        (start.heading_rad - end.heading_rad) / driven
    };
    let full = turn(FULL_MV);
    let low = turn(6500);
    assert!(full > 0.0, "heading turned clockwise: {full}");
    assert!(low > full, "low battery curves more: {low} vs {full}");
}

#[test]
fn braking_stops_faster_than_floating() {
    let coast = |brake| {
        let mut w = world("open", 0);
        run(&mut w, 500, drive(60, 60), brake, FULL_MV);
        let after = run(&mut w, 300, drive(0, 0), brake, FULL_MV);
        (after[2], w.shaft_speeds_deg_s()[2])
    };
    let (brake_deg, brake_speed) = coast(true);
    let (float_deg, float_speed) = coast(false);
    assert!(
        brake_deg < float_deg / 3.0,
        "brake {brake_deg}° vs float {float_deg}°"
    );
    assert!(
        brake_speed.abs() < 1.0,
        "braked wheel still at {brake_speed}°/s"
    );
    assert!(
        float_speed > 10.0,
        "floating wheel coasts: {float_speed}°/s"
    );
}

#[test]
fn one_second_at_power_100_from_rest_turns_a_wheel_just_over_700_degrees() {
    // Thesis appendix C: "1 second at SPEED 100 gives above 700 degrees (full battery)".
    let mut w = world("open", 0);
    let turned = run(&mut w, 1000, drive(100, 100), true, FULL_MV)[2];
    assert!((700.0..730.0).contains(&turned), "{turned}°");
}

#[test]
fn speed_follows_power_and_battery() {
    let steady = |pwm, mv| {
        let mut w = world("open", 0);
        run(&mut w, 500, drive(pwm, pwm), true, mv);
        // Left wheel (no drift bias), degrees over the next half second.
        run(&mut w, 500, drive(pwm, pwm), true, mv)[2]
    };
    let full = steady(100, FULL_MV);
    assert!(
        (full - 365.0).abs() < 5.0,
        "about 730°/s at power 100: {full}"
    );
    let half = steady(50, FULL_MV);
    assert!((half / full - 0.5).abs() < 0.01, "{half} vs {full}");
    let low = steady(100, 7000);
    assert!(
        (low / full - 7000.0 / f64::from(FULL_MV)).abs() < 0.01,
        "{low} vs {full}"
    );
    assert_eq!(steady(100, 0), 0.0);
}

#[test]
fn turning_in_place_at_a_wall_works() {
    let mut w = world("scenario-a", 2);
    w.set_pose(Pose::new(35.0, 30.0, 90f64.to_radians()));
    run(&mut w, 3000, drive(60, 60), true, FULL_MV);
    assert!(w.bumpers().0 || w.bumpers().1);
    let h0 = w.pose().heading_rad;
    // Right wheel back, left wheel forward: turn right (clockwise) in place.
    let mut swept = 0.0;
    let mut last = h0;
    let mut freed = false;
    for _ in 0..2000 {
        w.step(DT, drive(-50, 50), [true; 3], FULL_MV);
        freed |= w.bumpers() == (false, false);
        let h = w.pose().heading_rad;
        let mut d = h - last;
        if d > std::f64::consts::PI {
            d -= std::f64::consts::TAU;
        } else if d < -std::f64::consts::PI {
            d += std::f64::consts::TAU;
        }
        swept += d;
        last = h;
        assert!(!w.body_overlaps_wall(), "{:?}", w.pose());
    }
    assert!(
        swept < -std::f64::consts::FRAC_PI_2,
        "turned only {swept} rad"
    );
    // 2 s of spinning is about a full turn, so it may face the wall again at the end.
    assert!(freed, "never turned away from the wall");
}

#[test]
fn unattached_ports_read_as_nothing() {
    let mut w = world("scenario-a", 0);
    assert_eq!(w.analog_raw(0), 1023);
    assert_eq!(w.analog_raw(3), 1023);
    assert_eq!(w.analog_raw(200), 1023);
    assert_eq!(w.analog_raw(w.robot().ports.left_bumper), 1023);
    assert_eq!(w.sonar_ping(0), None);
    assert_eq!(w.sonar_ping(9), None);
    assert!(w.sonar_ping(3).is_some());
}

#[test]
fn odd_inputs_never_break_the_world() {
    let mut w = world("scenario-c", 5);
    for dt in [f64::NAN, -1.0, 0.0, f64::INFINITY, 1e9, 3.7] {
        w.step(dt, [i8::MIN, i8::MAX, i8::MIN], [false; 3], u16::MAX);
        assert!(w.pose().is_finite());
        assert!(!w.body_overlaps_wall());
    }
    w.set_pose(Pose::new(f64::NAN, 1e12, f64::INFINITY));
    assert!(w.pose().is_finite());
    w.set_pose(Pose::new(-500.0, -500.0, 0.0));
    let (lo, hi) = w.arena().bounds();
    let p = w.pose();
    assert!(p.x_cm > lo[0] && p.x_cm < hi[0] && p.y_cm > lo[1] && p.y_cm < hi[1]);
}

#[test]
fn sonar_sees_the_centre_block_of_scenario_b() {
    let mut w = world("scenario-b", 8);
    // Below the block (y 31..39), facing up at it from 20 cm.
    w.set_pose(Pose::new(52.5, 10.0, 90f64.to_radians()));
    let d = w.sonar_true_cm().unwrap();
    let expected = 31.0 - (10.0 + w.robot().geometry.sonar_forward_cm);
    assert!((d - expected).abs() < 1e-6, "{d} vs {expected}");
}

#[test]
fn ports_set_out_of_range_in_code_do_not_panic() {
    let mut robot = RobotConfig::default_thesis();
    robot.ports.right_wheel = 9;
    robot.ports.left_wheel = 200;
    let mut w = World::load("scenario-a", robot, 0).unwrap();
    let start = w.pose();
    assert_eq!(w.step(DT, [100, 100, 100], [true; 3], FULL_MV), [0.0; 3]);
    assert_eq!(w.pose(), start);
}

#[test]
fn a_corner_hit_squares_the_body_against_the_wall() {
    let mut w = world("scenario-a", 0);
    // Facing 20° left of the wall's normal, the right front corner is the higher one.
    w.set_pose(Pose::new(35.0, 40.0, 110f64.to_radians()));
    let mut first = None;
    for i in 0..4000 {
        w.step(DT, drive(60, 60), [true; 3], FULL_MV);
        if first.is_none() && (w.bumpers().0 || w.bumpers().1) {
            first = Some((i, w.bumpers()));
        }
    }
    let (_, which) = first.unwrap();
    assert_eq!(which, (false, true), "right corner first");
    assert_eq!(w.bumpers(), (true, true), "squared up: {:?}", w.pose());
    assert!(
        (w.pose().heading_rad.to_degrees() - 90.0).abs() < 1.0,
        "{:?}",
        w.pose()
    );
}

#[test]
fn a_nonsensical_config_built_in_code_stays_finite() {
    let mut robot = RobotConfig::default_thesis();
    robot.motor.time_constant_s = -1.0;
    robot.motor.max_speed_deg_s = f64::MAX;
    robot.geometry.track_cm = 0.0;
    let mut w = World::load("scenario-a", robot, 0).unwrap();
    for _ in 0..100 {
        let d = w.step(DT, drive(100, -100), [true; 3], u16::MAX);
        assert!(d.iter().all(|x| x.is_finite()), "{d:?}");
        assert!(w.pose().is_finite());
    }
}

#[test]
fn thesis_sonar_angle_limit_is_48_degrees_off_perpendicular() {
    // Thesis §5.1: facing a wall squarely, the wall stays visible while the robot turns up to
    // 90 - 42 = 48° away from the perpendicular, either way.
    let mut w = world("open", 0);
    for off in [0.0, 20.0, 40.0, 47.0, -47.0] {
        w.set_pose(Pose::new(200.0, 350.0, (90.0f64 + off).to_radians()));
        assert!(
            w.sonar_true_cm().is_some(),
            "{off}° off: should see the wall"
        );
    }
    for off in [49.0, -49.0, 70.0] {
        w.set_pose(Pose::new(200.0, 350.0, (90.0f64 + off).to_radians()));
        assert_eq!(w.sonar_true_cm(), None, "{off}° off: should miss the wall");
    }
}

#[test]
fn echoes_beyond_142_cm_are_often_lost() {
    let mut w = world("open", 21);
    let port = w.robot().ports.sonar;
    // The top wall 145 cm ahead of the sonar: in range, but in the unreliable band.
    let y = 400.0 - 145.0 - w.robot().geometry.sonar_forward_cm;
    w.set_pose(Pose::new(300.0, y, 90f64.to_radians()));
    assert!((w.sonar_true_cm().unwrap() - 145.0).abs() < 1e-6);
    let lost = (0..400).filter(|_| w.sonar_ping(port) == Some(255)).count();
    assert!((120..=280).contains(&lost), "{lost} of 400 lost");
    // At 100 cm only the general dropouts remain.
    w.set_pose(Pose::new(
        300.0,
        300.0 - w.robot().geometry.sonar_forward_cm,
        90f64.to_radians(),
    ));
    let lost = (0..400).filter(|_| w.sonar_ping(port) == Some(255)).count();
    assert!(lost < 30, "{lost} of 400 lost at 100 cm");
}

#[test]
fn jammed_wheels_stop_at_once_hold_the_body_and_turn_again_when_freed() {
    // The `stall@MS` fault's world: a held gear train, whatever the motors get.
    let mut w = world("scenario-a", 1);
    let rolled = run(&mut w, 300, drive(80, 80), false, FULL_MV);
    assert!(rolled[1] > 100.0 && rolled[2] > 100.0, "{rolled:?}");
    let at = w.pose();
    w.set_jammed(true);
    assert!(w.jammed());
    let held = run(&mut w, 500, drive(80, 80), false, FULL_MV);
    // Only the first millisecond's half step of the old speed gets through.
    assert!(held[1].abs() < 0.5 && held[2].abs() < 0.5, "{held:?}");
    assert_eq!(w.shaft_speeds_deg_s(), [0.0; 3]);
    let moved = ((w.pose().x_cm - at.x_cm).powi(2) + (w.pose().y_cm - at.y_cm).powi(2)).sqrt();
    assert!(moved < 0.05, "the body moved {moved} cm");
    w.set_jammed(false);
    let freed = run(&mut w, 300, drive(80, 80), false, FULL_MV);
    assert!(freed[1] > 100.0 && freed[2] > 100.0, "{freed:?}");
}
