//! SVG drawings of an arena and a recorded trajectory, and reading that trajectory from a
//! `trace.jsonl` file.
//!
//! This module owns the picture (walls, obstacles, a 10 cm grid, the path as a polyline,
//! start and end marks with headings, the poses where a bumper was pressed) and a lenient
//! reader that takes only what it needs from a trace: the `pose` of each `step` line (written
//! only by the virtual brick) and its bumper flags. The trace format itself belongs to
//! [`crate::trace`]; the `nxt-learn sim render` command and the run report call in here.
//!
//! Drawing uses plotters' SVG backend with plain shapes only (no fonts needed); the title is
//! added as an SVG `<text>` element.
//!
//! Key functions: [`render_svg`], [`render_track_svg`], [`read_track`].

use std::io::BufRead;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::sim::world::{Arena, Pose};

/// One recorded pose and whether a bumper was pressed there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    /// Where the robot was.
    pub pose: Pose,
    /// Whether either bumper contact was pressed.
    pub contact: bool,
}

/// What [`read_track`] found besides the poses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackInfo {
    /// The world named by the header's `sim:WORLD` link, if any (`sim` alone is scenario A).
    pub world: Option<String>,
    /// Step lines without a pose (recorded on a real robot, or by an older writer).
    pub steps_without_pose: usize,
    /// Whether an unterminated, unparsable last line was skipped (the writer was killed).
    pub truncated: bool,
}

/// Why a drawing or a trace could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The trace file could not be opened or read.
    // The I/O error is part of the message, not a `source`, so that both `to_string()` (the
    // report) and an anyhow chain show it exactly once.
    #[error("cannot read trace {path}: {error}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// A line of the trace is not what the format says.
    #[error("{path}:{line}: {message}")]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// plotters failed to draw.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The SVG could not be written.
    #[error("cannot write {path}: {error}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
}

/// Draw `arena` and the path through `trajectory` into the SVG file `out`.
pub fn render_svg(arena: &Arena, trajectory: &[Pose], out: &Path) -> Result<(), RenderError> {
    let track: Vec<TrackPoint> = trajectory
        .iter()
        .map(|&pose| TrackPoint {
            pose,
            contact: false,
        })
        .collect();
    render_track_svg(arena, &track, out)
}

/// Draw `arena` and `track` (contacts highlighted) into the SVG file `out`.
pub fn render_track_svg(
    arena: &Arena,
    track: &[TrackPoint],
    out: &Path,
) -> Result<(), RenderError> {
    let svg = render_track_string(arena, track)?;
    std::fs::write(out, svg).map_err(|error| RenderError::Write {
        path: out.to_path_buf(),
        error,
    })
}

/// Maps arena centimetres to SVG pixels (y up in the arena, down in SVG).
struct View {
    min: [f64; 2],
    max_y: f64,
    scale: f64,
    margin: f64,
}

impl View {
    fn new(arena: &Arena) -> (View, (u32, u32)) {
        let (min, max) = arena.bounds();
        let w = (max[0] - min[0]).max(1.0);
        let h = (max[1] - min[1]).max(1.0);
        // About 800 px for the long side, but no more than 8 px per cm.
        let scale = (800.0 / w.max(h)).clamp(0.5, 8.0);
        let margin = 30.0;
        let size = (
            to_px(w * scale + 2.0 * margin),
            to_px(h * scale + 2.0 * margin + HEADER_PX),
        );
        let view = View {
            min,
            max_y: max[1],
            scale,
            margin,
        };
        (view, (size.0.max(1) as u32, size.1.max(1) as u32))
    }

    fn px(&self, x: f64, y: f64) -> (i32, i32) {
        (
            to_px(self.margin + (x - self.min[0]) * self.scale),
            to_px(self.margin + HEADER_PX + (self.max_y - y) * self.scale),
        )
    }

    fn pts(&self, pts: &[[f64; 2]]) -> Vec<(i32, i32)> {
        pts.iter().map(|p| self.px(p[0], p[1])).collect()
    }
}

/// Room above the arena for the title lines.
const HEADER_PX: f64 = 30.0;

/// Round to a pixel, saturating (non-finite input lands at 0 rather than panicking).
fn to_px(v: f64) -> i32 {
    if v.is_finite() {
        v.round().clamp(-1.0e6, 1.0e6) as i32
    } else {
        0
    }
}

const FLOOR: RGBColor = RGBColor(246, 244, 238);
const GRID: RGBColor = RGBColor(226, 224, 216);
const WALL: RGBColor = RGBColor(40, 40, 40);
const OBSTACLE: RGBColor = RGBColor(120, 110, 100);
const PATH: RGBColor = RGBColor(30, 90, 200);
const START: RGBColor = RGBColor(20, 150, 60);
const END: RGBColor = RGBColor(200, 40, 40);
const CONTACT: RGBColor = RGBColor(240, 140, 0);

/// The SVG text of the drawing.
pub fn render_track_string(arena: &Arena, track: &[TrackPoint]) -> Result<String, RenderError> {
    let (view, size) = View::new(arena);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw(&root, &view, arena, track).map_err(|e| RenderError::Draw(e.to_string()))?;
        root.present()
            .map_err(|e| RenderError::Draw(e.to_string()))?;
    }
    let title = format!("{}: {}", arena.name, arena.description);
    let legend = format!(
        "{} poses, {} with a bumper pressed (orange); start green, end red",
        track.len(),
        track.iter().filter(|t| t.contact).count()
    );
    let x = to_px(view.margin);
    let text = format!(
        r#"<text x="{x}" y="18" font-family="sans-serif" font-size="14" fill="black">{}</text><text x="{x}" y="36" font-family="sans-serif" font-size="12" fill="dimgray">{}</text>"#,
        xml_escape(&title),
        xml_escape(&legend)
    );
    match svg.rfind("</svg>") {
        Some(end) => svg.insert_str(end, &text),
        None => return Err(RenderError::Draw("plotters wrote no </svg> tag".into())),
    }
    Ok(svg)
}

fn draw(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    view: &View,
    arena: &Arena,
    track: &[TrackPoint],
) -> Result<(), String> {
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    root.fill(&WHITE).map_err(e)?;
    root.draw(&Polygon::new(view.pts(&arena.boundary), FLOOR.filled()))
        .map_err(e)?;
    draw_grid(root, view, arena).map_err(e)?;
    for o in &arena.obstacles {
        root.draw(&Polygon::new(view.pts(&o.points), OBSTACLE.filled()))
            .map_err(e)?;
    }
    let mut outline = view.pts(&arena.boundary);
    if let Some(&first) = outline.first() {
        outline.push(first);
    }
    root.draw(&PathElement::new(outline, WALL.stroke_width(3)))
        .map_err(e)?;
    for w in &arena.walls {
        root.draw(&PathElement::new(view.pts(&w.points), WALL.stroke_width(3)))
            .map_err(e)?;
    }

    let path: Vec<(i32, i32)> = track
        .iter()
        .map(|t| view.px(t.pose.x_cm, t.pose.y_cm))
        .collect();
    root.draw(&PathElement::new(path, PATH.stroke_width(1)))
        .map_err(e)?;
    for t in track.iter().filter(|t| t.contact) {
        root.draw(&Circle::new(
            view.px(t.pose.x_cm, t.pose.y_cm),
            2,
            CONTACT.filled(),
        ))
        .map_err(e)?;
    }
    if let (Some(first), Some(last)) = (track.first(), track.last()) {
        mark(root, view, first.pose, START).map_err(e)?;
        mark(root, view, last.pose, END).map_err(e)?;
    }
    Ok(())
}

/// A circle at the pose with a short line showing the heading.
fn mark(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    view: &View,
    pose: Pose,
    color: RGBColor,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let at = view.px(pose.x_cm, pose.y_cm);
    let tip = view.px(
        pose.x_cm + 8.0 * pose.heading_rad.cos(),
        pose.y_cm + 8.0 * pose.heading_rad.sin(),
    );
    root.draw(&Circle::new(at, 6, color.stroke_width(2)))?;
    root.draw(&PathElement::new(vec![at, tip], color.stroke_width(2)))
}

fn draw_grid(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    view: &View,
    arena: &Arena,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let (min, max) = arena.bounds();
    let step = if max[0] - min[0] > 250.0 { 50.0 } else { 10.0 };
    let mut x = (min[0] / step).ceil() * step;
    while x <= max[0] {
        root.draw(&PathElement::new(
            vec![view.px(x, min[1]), view.px(x, max[1])],
            GRID.stroke_width(1),
        ))?;
        x += step;
    }
    let mut y = (min[1] / step).ceil() * step;
    while y <= max[1] {
        root.draw(&PathElement::new(
            vec![view.px(min[0], y), view.px(max[0], y)],
            GRID.stroke_width(1),
        ))?;
        y += step;
    }
    Ok(())
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Read the poses of a `trace.jsonl`: every `"kind":"step"` line with a `"pose"`, in order,
/// with `contact` set when `left_bumper` or `right_bumper` is true. Other kinds are skipped.
/// An unterminated, unparsable last line is skipped (see [`TrackInfo::truncated`]); any other
/// bad line is an error naming the line.
pub fn read_track(path: &Path) -> Result<(Vec<TrackPoint>, TrackInfo), RenderError> {
    let file = std::fs::File::open(path).map_err(|error| RenderError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    let mut reader = std::io::BufReader::new(file);
    let mut track = Vec::new();
    let mut info = TrackInfo::default();
    let mut buf = String::new();
    let mut line_no = 0;
    loop {
        buf.clear();
        let n = reader
            .read_line(&mut buf)
            .map_err(|error| RenderError::Read {
                path: path.to_path_buf(),
                error,
            })?;
        if n == 0 {
            break;
        }
        line_no += 1;
        let text = buf.trim();
        if text.is_empty() {
            continue;
        }
        let bad = |message: String| RenderError::BadLine {
            path: path.to_path_buf(),
            line: line_no,
            message,
        };
        let value: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(err) if !buf.ends_with('\n') => {
                tracing::warn!(
                    "{}:{line_no}: skipping the unterminated last line ({err})",
                    path.display()
                );
                info.truncated = true;
                break;
            }
            Err(err) => return Err(bad(format!("not a JSON object: {err}"))),
        };
        let kind = value
            .get("kind")
            .and_then(|k| k.as_str())
            .ok_or_else(|| bad("no \"kind\" field; is this a trace.jsonl?".into()))?;
        match kind {
            "header" => info.world = header_world(&value),
            "step" => match value.get("pose") {
                None | Some(serde_json::Value::Null) => info.steps_without_pose += 1,
                Some(p) => {
                    let pose = parse_pose(p).ok_or_else(|| {
                        bad(format!(
                            "\"pose\" must be [x_cm, y_cm, heading_rad] with finite numbers, got {p}"
                        ))
                    })?;
                    let pressed = |k: &str| value.get(k).and_then(|b| b.as_bool()) == Some(true);
                    track.push(TrackPoint {
                        pose,
                        contact: pressed("left_bumper") || pressed("right_bumper"),
                    });
                }
            },
            _ => {}
        }
    }
    Ok((track, info))
}

fn parse_pose(v: &serde_json::Value) -> Option<Pose> {
    let a = v.as_array()?;
    if a.len() != 3 {
        return None;
    }
    let n: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
    let pose = Pose {
        x_cm: *n.first()?,
        y_cm: *n.get(1)?,
        heading_rad: *n.get(2)?,
    };
    pose.is_finite().then_some(pose)
}

fn header_world(v: &serde_json::Value) -> Option<String> {
    let link = v.get("link")?.as_str()?;
    match link.strip_prefix("sim") {
        Some("") => Some("scenario-a".to_string()),
        Some(rest) => rest.strip_prefix(':').map(str::to_string),
        None => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawing_has_walls_path_and_title() {
        let arena = Arena::load("scenario-b").unwrap();
        let track: Vec<TrackPoint> = (0..20)
            .map(|i| TrackPoint {
                pose: Pose::new(20.0 + f64::from(i), 30.0, 0.0),
                contact: i == 19,
            })
            .collect();
        let svg = render_track_string(&arena, &track).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
        assert!(svg.contains("scenario-b"));
        assert!(svg.contains("20 poses, 1 with a bumper pressed"), "legend");
        assert!(
            svg.matches("<polyline").count() >= 3,
            "walls and path drawn"
        );
    }

    #[test]
    fn header_link_names_the_world() {
        let v: serde_json::Value = serde_json::json!({"kind":"header","link":"sim:scenario-c"});
        assert_eq!(header_world(&v).as_deref(), Some("scenario-c"));
        let v = serde_json::json!({"kind":"header","link":"sim"});
        assert_eq!(header_world(&v).as_deref(), Some("scenario-a"));
        let v = serde_json::json!({"kind":"header","link":"usb"});
        assert_eq!(header_world(&v), None);
    }
}
