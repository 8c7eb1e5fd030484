//! Arenas: the walls and obstacles of a world and where the robot starts, read from
//! `configs/worlds/<name>.toml`. This module owns the file format and its checks (errors carry
//! `file:line:column`); the physics that uses the arena lives in the parent module.
//!
//! # Format
//!
//! Coordinates are centimetres with the origin at the bottom-left, x to the right, y up; headings
//! are degrees counter-clockwise from +x (90 = facing up).
//!
//! ```toml
//! name = "scenario-b"
//! description = "105 x 70 cm enclosure with a 35 x 8 cm obstacle in the centre"
//! boundary = [[0, 0], [105, 0], [105, 70], [0, 70]]   # closed outer wall
//!
//! [start]
//! x_cm = 17.5
//! y_cm = 35.0
//! heading_deg = 90.0
//!
//! [[obstacles]]                                        # closed polygons
//! name = "block"
//! points = [[35, 31], [70, 31], [70, 39], [35, 39]]
//!
//! [[walls]]                                            # open polylines
//! name = "divider"
//! points = [[10, 10], [10, 40]]
//! ```

use serde::{Deserialize, Serialize};
use toml::Spanned;

use super::geom::{point_in_polygon, segment_distance, Segment, Vec2};
use super::Pose;
use nxt_common::configs::{self, ConfigKind, FindError, Located};

/// The walls and obstacles of one world and the robot's start pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Arena {
    /// Short name (`scenario-a`).
    pub name: String,
    /// One line for people.
    pub description: String,
    /// The outer wall, a closed polygon of `[x_cm, y_cm]` points.
    pub boundary: Vec<[f64; 2]>,
    /// Obstacles inside, each a closed polygon.
    pub obstacles: Vec<Shape>,
    /// Free-standing walls, each an open polyline.
    pub walls: Vec<Shape>,
    /// Where the robot is put at the start (and on reset).
    pub start: Pose,
}

/// A named list of points: a polygon (obstacle) or a polyline (wall).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Shape {
    /// Label for summaries and drawings.
    pub name: String,
    /// `[x_cm, y_cm]` points.
    pub points: Vec<[f64; 2]>,
}

/// Why a world could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The name or path did not lead to a file.
    #[error(transparent)]
    Find(#[from] FindError),
    /// Bad TOML or a bad value, at a position in the file.
    #[error(transparent)]
    At(Located),
    /// The robot's body overlaps a wall at the arena's start pose.
    #[error("in world {world:?} the robot does not fit at the start pose ({:.1}, {:.1}); move [start] away from the walls or use a smaller robot", pose.x_cm, pose.y_cm)]
    StartBlocked {
        /// The arena's name.
        world: String,
        /// The start pose.
        pose: Pose,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ArenaFile {
    name: String,
    #[serde(default)]
    description: String,
    boundary: Spanned<Vec<Point>>,
    start: Spanned<StartFile>,
    #[serde(default)]
    obstacles: Vec<ShapeFile>,
    #[serde(default)]
    walls: Vec<ShapeFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StartFile {
    x_cm: f64,
    y_cm: f64,
    heading_deg: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ShapeFile {
    #[serde(default)]
    name: String,
    points: Spanned<Vec<Point>>,
}

/// `[x_cm, y_cm]`, exactly two numbers: serde's `[f64; 2]` ignores a third, so a 3-D point
/// was accepted and its z silently dropped.
struct Point([f64; 2]);

impl<'de> Deserialize<'de> for Point {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Point;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a point [x_cm, y_cm] (two numbers)")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut a: A) -> Result<Point, A::Error> {
                use serde::de::Error;
                let mut xy = [0.0; 2];
                for (i, v) in xy.iter_mut().enumerate() {
                    *v = a
                        .next_element::<f64>()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                let mut n = 2;
                while a.next_element::<serde::de::IgnoredAny>()?.is_some() {
                    n += 1;
                }
                if n > 2 {
                    return Err(A::Error::custom(format!(
                        "a point has 2 coordinates [x_cm, y_cm], got {n} (the arena is flat)"
                    )));
                }
                Ok(Point(xy))
            }
        }
        d.deserialize_seq(V)
    }
}

fn points(v: Vec<Point>) -> Vec<[f64; 2]> {
    v.into_iter().map(|p| p.0).collect()
}

impl Arena {
    /// Load an arena by name (`scenario-a`, `scenario-b`, `scenario-c`, `open`; `./configs/worlds/`
    /// first, then the copies in the binary) or by path.
    pub fn load(name_or_path: &str) -> Result<Arena, WorldError> {
        let src = configs::find(ConfigKind::World, name_or_path)?;
        Arena::from_toml(&src.text, &src.origin)
    }

    /// Parse and check an arena; `origin` names the file in error messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Arena, WorldError> {
        let at = |offset: usize, message: String| {
            WorldError::At(Located::at(text, origin, offset, message))
        };
        let file: ArenaFile = toml::from_str(text).map_err(|e| {
            at(
                e.span().map_or(0, |s| s.start),
                e.message().trim_end().to_string(),
            )
        })?;

        let boundary_at = file.boundary.span().start;
        let boundary = points(file.boundary.into_inner());
        check_points(&boundary, 3, "boundary").map_err(|m| at(boundary_at, m))?;
        check_polygon(&boundary, "boundary").map_err(|m| at(boundary_at, m))?;
        let outline: Vec<Vec2> = boundary.iter().map(|p| Vec2::new(p[0], p[1])).collect();

        // An obstacle is a closed polygon (3 points or more, not crossing itself), a wall an
        // open polyline (2 or more); both stand inside the boundary.
        let shapes = |files: Vec<ShapeFile>, kind: &str, closed: bool| {
            let mut shapes = Vec::new();
            for (i, f) in files.into_iter().enumerate() {
                let span = f.points.span().start;
                let name = label(f.name, kind, i);
                let points = points(f.points.into_inner());
                let what = format!("{kind} {name:?}");
                check_points(&points, if closed { 3 } else { 2 }, &what)
                    .map_err(|m| at(span, m))?;
                if closed {
                    check_polygon(&points, &what).map_err(|m| at(span, m))?;
                }
                check_inside(&points, &outline, &what).map_err(|m| at(span, m))?;
                shapes.push(Shape { name, points });
            }
            Ok::<_, WorldError>(shapes)
        };
        let obstacles = shapes(file.obstacles, "obstacle", true)?;
        let walls = shapes(file.walls, "wall", false)?;

        let start_at = file.start.span().start;
        let s = file.start.into_inner();
        if !(s.x_cm.is_finite() && s.y_cm.is_finite() && s.heading_deg.is_finite()) {
            return Err(at(start_at, "start has a non-finite value".into()));
        }
        let p = Vec2::new(s.x_cm, s.y_cm);
        if !point_in_polygon(p, &outline) {
            return Err(at(
                start_at,
                format!(
                    "start ({}, {}) is outside the boundary; put the robot inside the arena",
                    s.x_cm, s.y_cm
                ),
            ));
        }
        if let Some(o) = obstacles
            .iter()
            .find(|o| point_in_polygon(p, &to_vecs(&o.points)))
        {
            return Err(at(
                start_at,
                format!(
                    "start ({}, {}) is inside obstacle {:?}; move it to free floor",
                    s.x_cm, s.y_cm, o.name
                ),
            ));
        }
        Ok(Arena {
            name: file.name,
            description: file.description,
            boundary,
            obstacles,
            walls,
            start: Pose::new(s.x_cm, s.y_cm, s.heading_deg.to_radians()),
        })
    }

    /// Every wall piece: the closed boundary, the closed obstacles and the open walls.
    pub fn segments(&self) -> Vec<Segment> {
        let mut out = Vec::new();
        let mut add = |pts: &[[f64; 2]], closed: bool| {
            let n = pts.len();
            let edges = if closed { n } else { n.saturating_sub(1) };
            for i in 0..edges {
                let (a, b) = (pts[i], pts[(i + 1) % n]);
                if let Some(s) = Segment::new(Vec2::new(a[0], a[1]), Vec2::new(b[0], b[1])) {
                    out.push(s);
                }
            }
        };
        add(&self.boundary, true);
        for o in &self.obstacles {
            add(&o.points, true);
        }
        for w in &self.walls {
            add(&w.points, false);
        }
        out
    }

    /// The bounding box of the boundary: `([min_x, min_y], [max_x, max_y])`.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in &self.boundary {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if !lo[0].is_finite() {
            return ([0.0; 2], [0.0; 2]);
        }
        (lo, hi)
    }

    /// Floor area inside the boundary minus the obstacles, in cm².
    pub fn free_area_cm2(&self) -> f64 {
        polygon_area(&self.boundary).abs()
            - self
                .obstacles
                .iter()
                .map(|o| polygon_area(&o.points).abs())
                .sum::<f64>()
    }

    /// The outer wall as vectors.
    pub(crate) fn outline(&self) -> Vec<Vec2> {
        to_vecs(&self.boundary)
    }
}

fn to_vecs(pts: &[[f64; 2]]) -> Vec<Vec2> {
    pts.iter().map(|p| Vec2::new(p[0], p[1])).collect()
}

fn label(name: String, kind: &str, i: usize) -> String {
    if name.is_empty() {
        format!("{kind} {}", i + 1)
    } else {
        name
    }
}

fn check_points(points: &[[f64; 2]], min: usize, what: &str) -> Result<(), String> {
    if points.len() < min {
        return Err(format!(
            "{what} has {} point(s); it needs at least {min}",
            points.len()
        ));
    }
    if let Some(p) = points
        .iter()
        .find(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(format!("{what} has a non-finite point {p:?}"));
    }
    if let Some(p) = points
        .iter()
        .find(|p| p[0].abs() > 100_000.0 || p[1].abs() > 100_000.0)
    {
        return Err(format!(
            "{what} point {p:?} is more than 1 km away; coordinates are centimetres"
        ));
    }
    Ok(())
}

/// A closed outline must enclose some area and must not cross itself (a "bowtie" has no
/// inside the physics and the sonar could agree on).
fn check_polygon(pts: &[[f64; 2]], what: &str) -> Result<(), String> {
    let v = to_vecs(pts);
    let n = v.len();
    let edge = |i: usize| Segment::new(v[i], v[(i + 1) % n]);
    for i in 0..n {
        for j in i + 2..n {
            // Edges i and j share a corner when adjacent (j = i + 1, or the last and first).
            if i == 0 && j == n - 1 {
                continue;
            }
            if let (Some(a), Some(b)) = (edge(i), edge(j)) {
                if segment_distance(&a, &b) < 1e-9 {
                    return Err(format!(
                        "{what} crosses itself: edge {} ({:?} → {:?}) meets edge {} ({:?} → {:?}); list its corners in order around it",
                        i + 1,
                        pts[i],
                        pts[(i + 1) % n],
                        j + 1,
                        pts[j],
                        pts[(j + 1) % n]
                    ));
                }
            }
        }
    }
    if polygon_area(pts).abs() < 1.0 {
        return Err(format!(
            "{what} encloses no area (under 1 cm²); list its corners in order around it"
        ));
    }
    Ok(())
}

fn check_inside(points: &[[f64; 2]], outline: &[Vec2], what: &str) -> Result<(), String> {
    // A point exactly on the boundary counts as inside, so walls may touch the outer wall.
    let on_or_in = |p: Vec2| {
        point_in_polygon(p, outline)
            || (0..outline.len()).any(|i| {
                Segment::new(outline[i], outline[(i + 1) % outline.len()])
                    .is_some_and(|s| s.distance(p) < 1e-6)
            })
    };
    match points.iter().find(|p| !on_or_in(Vec2::new(p[0], p[1]))) {
        Some(p) => Err(format!(
            "{what} point {p:?} lies outside the boundary; keep everything inside the outer wall"
        )),
        None => Ok(()),
    }
}

/// Signed area (shoelace formula).
fn polygon_area(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    (0..n)
        .map(|i| {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}
