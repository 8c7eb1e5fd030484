#![allow(clippy::unwrap_used)]
//! Every shipped world loads and fits the thesis robot; a malformed world names file:line:column.

use nxt_learn::configs::Located;
use nxt_learn::robot::RobotConfig;
use nxt_learn::sim::world::{Arena, World, WorldError};

use crate::common;

#[test]
fn all_four_worlds_load_and_the_robot_fits() {
    for (name, w, h) in [
        ("scenario-a", 70.0, 70.0),
        ("scenario-b", 105.0, 70.0),
        ("scenario-c", 200.0, 125.0),
        ("open", 400.0, 400.0),
    ] {
        let world = World::load(name, RobotConfig::default_thesis(), 0).unwrap();
        let (lo, hi) = world.arena().bounds();
        assert_eq!((hi[0] - lo[0], hi[1] - lo[1]), (w, h), "{name}");
        assert!(!world.body_overlaps_wall(), "{name}");
        assert_eq!(world.bumpers(), (false, false), "{name}");
    }
}

#[test]
fn scenario_b_has_the_thesis_obstacle_and_c_its_chamfered_corners() {
    let b = Arena::load("scenario-b").unwrap();
    assert_eq!(b.obstacles.len(), 1);
    let xs: Vec<f64> = b.obstacles[0].points.iter().map(|p| p[0]).collect();
    let ys: Vec<f64> = b.obstacles[0].points.iter().map(|p| p[1]).collect();
    let span = |v: &[f64]| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert_eq!((span(&xs), span(&ys)), (35.0, 8.0));
    let c = Arena::load("scenario-c").unwrap();
    assert_eq!(c.boundary.len(), 8);
    assert_eq!(c.obstacles.len(), 2);
    // Every interior angle of the boundary is 135°.
    let n = c.boundary.len();
    for i in 0..n {
        let (p, q, r) = (
            c.boundary[(i + n - 1) % n],
            c.boundary[i],
            c.boundary[(i + 1) % n],
        );
        let a = [p[0] - q[0], p[1] - q[1]];
        let b = [r[0] - q[0], r[1] - q[1]];
        let cos = (a[0] * b[0] + a[1] * b[1]) / (a[0].hypot(a[1]) * b[0].hypot(b[1]));
        assert!((cos.acos().to_degrees() - 135.0).abs() < 1e-9, "corner {i}");
    }
}

/// A 20 cm square world: the thesis robot does not fit at its start.
const TINY: &str = "name = \"tiny\"\nboundary = [[0, 0], [20, 0], [20, 20], [0, 20]]\n[start]\nx_cm = 10.0\ny_cm = 10.0\nheading_deg = 0.0\n";

fn write(dir: &tempfile::TempDir, text: &str) -> String {
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

/// The arena `text`, written to `dir`, fails to load: where and why, as [`at`] reads it.
fn arena_error(dir: &tempfile::TempDir, text: &str) -> (String, usize, usize, String) {
    at(Arena::load(&write(dir, text)).unwrap_err())
}

fn at(err: WorldError) -> (String, usize, usize, String) {
    match err {
        WorldError::At(Located {
            origin,
            line,
            column,
            message,
        }) => (origin, line, column, message),
        other => panic!("expected a positioned error, got {other}"),
    }
}

#[test]
fn malformed_world_names_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    // A syntax error on line 3.
    let path = write(
        &dir,
        "name = \"x\"\nboundary = [[0, 0], [10, 0], [10, 10]]\nstart = { x_cm = 5, y_cm = \n",
    );
    let err = Arena::load(&path).unwrap_err();
    let shown = err.to_string();
    let (origin, line, _, _) = at(err);
    assert_eq!(origin, path);
    assert_eq!(line, 3, "{shown}");
    assert!(shown.starts_with(&format!("{path}:3:")), "{shown}");

    // A boundary with two points: the error points at the value on line 2, column 12.
    let (_, line, column, message) = arena_error(
        &dir,
        "name = \"x\"\nboundary = [[0, 0], [10, 0]]\n[start]\nx_cm = 5.0\ny_cm = 5.0\nheading_deg = 0.0\n",
    );
    assert_eq!((line, column), (2, 12), "{message}");
    assert!(message.contains("at least 3"), "{message}");

    // A start outside the arena points at the [start] table.
    let (_, line, _, message) = arena_error(
        &dir,
        "name = \"x\"\nboundary = [[0, 0], [100, 0], [100, 100], [0, 100]]\n[start]\nx_cm = 500.0\ny_cm = 5.0\nheading_deg = 0.0\n",
    );
    assert!(line >= 3, "{line}: {message}");
    assert!(message.contains("outside the boundary"), "{message}");

    // An unknown key is named.
    let (_, line, _, message) = arena_error(
        &dir,
        "name = \"x\"\ncolour = \"red\"\nboundary = [[0, 0], [100, 0], [100, 100], [0, 100]]\n[start]\nx_cm = 50.0\ny_cm = 50.0\nheading_deg = 0.0\n",
    );
    assert_eq!(line, 2, "{message}");
    assert!(message.contains("colour"), "{message}");
}

#[test]
fn a_robot_too_big_for_the_start_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir, TINY);
    let err = World::load(&path, RobotConfig::default_thesis(), 0).unwrap_err();
    assert!(matches!(err, WorldError::StartBlocked { .. }), "{err}");
    assert!(err.to_string().contains("does not fit"), "{err}");
}

#[test]
fn unknown_world_lists_the_known_ones() {
    let err = Arena::load("scenario-z").unwrap_err().to_string();
    assert!(err.contains("scenario-a") && err.contains("open"), "{err}");
}

/// Issue 18 item 10: shapes that have no sensible inside, and points that are not 2-D.
#[test]
fn bowties_flat_obstacles_and_3d_points_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let head = "name = \"x\"\n";
    let start = "[start]\nx_cm = 20.0\ny_cm = 20.0\nheading_deg = 0.0\n";
    let square = "boundary = [[0, 0], [100, 0], [100, 100], [0, 100]]\n";
    for (body, want, line) in [
        (
            "boundary = [[0, 0], [100, 100], [100, 0], [0, 100]]\n".to_string() + start,
            "boundary crosses itself",
            2,
        ),
        (
            format!("{square}{start}[[obstacles]]\nname = \"flat\"\npoints = [[50, 50], [60, 50], [70, 50]]\n"),
            "obstacle \"flat\" encloses no area",
            9,
        ),
        (
            format!("{square}{start}[[obstacles]]\nname = \"bow\"\npoints = [[50, 50], [70, 70], [70, 50], [50, 70]]\n"),
            "obstacle \"bow\" crosses itself",
            9,
        ),
        (
            "boundary = [[0, 0, 5], [100, 0], [100, 100], [0, 100]]\n".to_string() + start,
            "2 coordinates [x_cm, y_cm], got 3",
            2,
        ),
    ] {
        let (_, l, _, message) = arena_error(&dir, &format!("{head}{body}"));
        assert!(message.contains(want), "{body}: {message}");
        assert_eq!(l, line, "{body}: {message}");
    }
}

/// `sim show` runs the same checks as a run: a world whose start the robot does not fit is an
/// error there too.
#[test]
fn sim_show_refuses_what_a_run_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(&dir, TINY);
    let out = common::nxt_process()
        .args(["sim", "show", "--world", &path, "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("does not fit"), "{err}");
}
