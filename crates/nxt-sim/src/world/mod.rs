//! The 2D world of the virtual brick: an [`Arena`] of walls and obstacles, the robot's body on
//! two driven wheels, its two bumper contacts and its ultrasonic sensor.
//!
//! The firmware emulation ([`crate::firmware`]) owns time and the brick's registers; it
//! calls [`World::step`] once per simulated millisecond with the applied PWM of each output and
//! reads sensors through [`World::analog_raw`] and [`World::sonar_take`] with
//! [`World::sonar_reading`] ([`World::sonar_ping`] in one call). This module does no
//! I/O beyond loading TOML and reads no clock: time is the `dt_s` argument, randomness comes
//! from the seed given to [`World::new`], so a world is deterministic.
//!
//! Physics, kept simple and robust:
//! * each wheel's shaft speed follows the applied power with a first-order lag
//!   ([`crate::robot::MotorModel`]); braking stops it fast, floating lets it coast;
//! * the body moves by differential-drive kinematics and never overlaps a wall. Against a
//!   wall it takes, each sub-step, the motion nearest to what the wheels ask for that keeps
//!   it out (`World::roll`): the wheels slip by the difference (the reason the thesis
//!   penalises bumper contacts), and skidding sideways costs `geometry.skid_cost` times more
//!   than slipping along the tyres. So pushed flat into a wall the body stops while the
//!   wheels turn; a corner that hits first makes it pivot on the other wheel and square up;
//!   a spin whose leading corner meets a wall backs it off along the wall; turning away from
//!   a wall that presses a bar end frees it, turning into it holds it — the asymmetry the
//!   thesis robot's recorded transitions show (`tests/world_calibration.rs`);
//! * the bumper is a bar, wider than the body on the thesis robot: a wall within
//!   `press_tolerance_cm` of its half of the face or of its end on that side presses a switch;
//! * the sonar casts a few rays over its cone and answers the nearest echo, with the thesis's
//!   grazing-angle loss, range limit, noise and dropouts.
//!
//! The robot can never leave the arena: a move whose centre would end outside the boundary is
//! refused. No input (NaN, huge `dt`, out-of-range ports) can panic or produce NaN.
//!
//! Key type: [`World`].

mod arena;
pub mod geom;

use std::cell::Cell;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use arena::{Arena, Shape, WorldError};
use geom::{
    point_in_polygon, polygon_segment_overlap, ray_hit, segment_near, separating_axis, Segment,
    Vec2,
};

use crate::robot::RobotConfig;
use nxt_common::fmath;

/// Longest physics sub-step; a longer `dt_s` is split so walls cannot be tunnelled through.
const MAX_SUBSTEP_S: f64 = 0.002;
/// Longest `dt_s` honoured in one call (bounds the work a single call can do).
const MAX_STEP_S: f64 = 10.0;
/// Body/wall pairs closer than this limit the next sub-step's rolling motion, cm (a sub-step
/// moves the body well under 0.1 cm).
const ROLL_MARGIN_CM: f64 = 0.5;
/// How close rolling may bring the body to a wall, cm (keeps the exact overlap test clear).
const ROLL_CLEARANCE_CM: f64 = 0.001;
/// Collision passes per sub-step before giving up and keeping the previous pose.
const RESOLVE_PASSES: usize = 4;

/// Where the robot is: the middle of its wheel axle and the direction it faces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// x of the axle centre, cm.
    pub x_cm: f64,
    /// y of the axle centre, cm.
    pub y_cm: f64,
    /// Facing, radians counter-clockwise from +x, kept in (−π, π].
    pub heading_rad: f64,
}

impl Pose {
    /// A pose from its parts (the heading is normalised).
    pub fn new(x_cm: f64, y_cm: f64, heading_rad: f64) -> Pose {
        Pose {
            x_cm,
            y_cm,
            heading_rad: wrap_angle(heading_rad),
        }
    }

    /// `[x_cm, y_cm, heading_rad]`, the form used in `trace.jsonl`.
    pub fn to_array(self) -> [f64; 3] {
        [self.x_cm, self.y_cm, self.heading_rad]
    }

    /// Whether all three numbers are finite.
    pub fn is_finite(&self) -> bool {
        self.x_cm.is_finite() && self.y_cm.is_finite() && self.heading_rad.is_finite()
    }

    fn position(&self) -> Vec2 {
        Vec2::new(self.x_cm, self.y_cm)
    }
}

impl From<[f64; 3]> for Pose {
    fn from(a: [f64; 3]) -> Pose {
        Pose::new(a[0], a[1], a[2])
    }
}

fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let tau = std::f64::consts::TAU;
    // `rem_euclid` is `a % tau` (exact: `a` itself when |a| < tau) plus tau when negative;
    // its `fmod` is worth skipping in the common case, with the same result.
    let r = if a.abs() < tau {
        if a < 0.0 {
            a + tau
        } else {
            a
        }
    } else {
        a.rem_euclid(tau)
    };
    if r > std::f64::consts::PI {
        r - tau
    } else {
        r
    }
}

/// The robot's outline and bumper contacts in its own frame, derived once from the config.
#[derive(Debug, Clone)]
struct Body {
    /// Convex outline, counter-clockwise: rear corners, the two points where the sides meet
    /// the bumper (the 45° cuts of a narrow bumper, or the rear ends of a bar wider than the
    /// body), bumper face corners.
    outline: [Vec2; 6],
    /// Largest distance of the outline from the axle centre (broad-phase radius).
    reach: f64,
    /// Smallest distance of the outline from the axle centre, inside it (0 if the centre is
    /// not inside): a body that overlaps no wall keeps its centre this far from every wall.
    inset: f64,
    /// Each switch's contact faces: its half of the bar's front face and, for a bar wider than
    /// the body, the bar's end on that side (a wall touching either pushes that switch).
    left_contact: [(Vec2, Vec2); 2],
    right_contact: [(Vec2, Vec2); 2],
    /// Whether every end of those faces is one of outline corners 1 to 4 or lies on the
    /// front face between corners 2 and 3 (the bar's gap ends, when the gap is no wider than
    /// the bar): then, turned and placed anywhere, the faces lie in those corners' box.
    faces_in_front: bool,
    /// Whether a switch's state can be carried to a nearby pose
    /// ([`World::carried`]): a wall within the press tolerance (and a micrometre) of
    /// a contact face is then among the walls `World::fill_near` keeps for any pose, as the
    /// faces lie in the outline's box (`faces_in_front`) and such a wall is within the disc
    /// of the body's reach + 0.5 cm about the axle.
    holds_contacts: bool,
    /// The largest distance of a contact face's end from the axle centre: no point of a face
    /// is farther (a face is a straight piece between its ends).
    face_reach: f64,
    sonar: Vec2,
    /// Centimetres of floor per degree of wheel rotation, and the skid weight
    /// ([`World::skid_scale`]): fixed by the config, so worked out once rather than (the
    /// latter with a square root) in every sub-step that needs them; the same expressions,
    /// so the same bits.
    deg_to_cm: f64,
    skid_scale: f64,
}

impl Body {
    fn new(robot: &RobotConfig) -> Body {
        let g = &robot.geometry;
        let hw = g.body_width_cm / 2.0;
        let hb = g.bumper_width_cm / 2.0;
        let front = g.bumper_front_cm;
        let rear = -g.body_rear_cm;
        // A narrow bumper meets the sides through 45° cuts; a wide bar's ends are its depth
        // long. The outline is the convex hull either way (what a straight wall can touch).
        let (side_x, side_y) = if hb <= hw {
            (front - (hw - hb), hw)
        } else {
            (front - g.bumper_depth_cm.min(front - rear), hb)
        };
        let outline = [
            Vec2::new(rear, -hw),
            Vec2::new(side_x, -side_y),
            Vec2::new(front, -hb),
            Vec2::new(front, hb),
            Vec2::new(side_x, side_y),
            Vec2::new(rear, hw),
        ];
        let reach = outline.iter().map(|p| p.len()).fold(0.0, f64::max);
        // The centre's signed distance to each edge line (positive to the left of an edge,
        // inside a counter-clockwise outline); cut corners can make an edge vanish.
        let inset = (0..outline.len())
            .filter_map(|i| Segment::new(outline[i], outline[(i + 1) % outline.len()]))
            .map(|e| e.dir.cross(Vec2::default().minus(e.a)))
            .fold(f64::INFINITY, f64::min)
            .max(0.0);
        let gap = (g.bumper_gap_cm / 2.0).min(hb);
        // A narrow bumper's cut corners are body, not bumper: its "end" is the face corner.
        let end_x = if hb <= hw { front } else { side_x };
        let left_contact = [
            (Vec2::new(front, gap), Vec2::new(front, hb)),
            (Vec2::new(front, hb), Vec2::new(end_x, hb)),
        ];
        let right_contact = [
            (Vec2::new(front, -hb), Vec2::new(front, -gap)),
            (Vec2::new(end_x, -hb), Vec2::new(front, -hb)),
        ];
        let face_reach = left_contact
            .iter()
            .chain(&right_contact)
            .flat_map(|&(a, b)| [a.len(), b.len()])
            .fold(0.0, f64::max);
        let tol = g.press_tolerance_cm;
        Body {
            outline,
            reach,
            inset: if inset.is_finite() { inset } else { 0.0 },
            // The ends (end_x, ±hb) are corners 2 and 3 of a narrow bumper, 1 and 4 of a
            // wide one; (front, ±hb) are corners 2 and 3.
            faces_in_front: gap.abs() <= hb,
            left_contact,
            right_contact,
            holds_contacts: gap.abs() <= hb
                && face_reach + tol + CLEAR_SLACK_CM < reach + ROLL_MARGIN_CM,
            face_reach,
            sonar: Vec2::new(g.sonar_forward_cm, 0.0),
            deg_to_cm: std::f64::consts::PI / 180.0 * g.wheel_diameter_cm / 2.0,
            skid_scale: g.skid_cost.max(1e-6).sqrt(),
        }
    }
}

/// A robot in an arena: the physics and sensors the virtual brick drives.
///
/// Methods come in three families:
/// * input: [`World::step`] (advance time with the motors' PWM), [`World::set_pose`],
///   [`World::reset`], [`World::set_jammed`];
/// * sensors, as the firmware reads them: [`World::analog_raw`], [`World::sonar_ping`]
///   (draws from the seeded noise stream), or split in two, [`World::sonar_take`] and
///   [`World::sonar_reading`];
/// * getters for tests, traces and drawings: [`World::pose`], [`World::bumpers`],
///   [`World::body_blocked`], [`World::sonar_true_cm`], [`World::shaft_speeds_deg_s`],
///   [`World::outline`], [`World::arena`], [`World::robot`].
#[derive(Debug, Clone)]
pub struct World {
    arena: Arena,
    robot: RobotConfig,
    body: Body,
    segments: Vec<Segment>,
    outline: Vec<Vec2>,
    pose: Pose,
    /// Shaft speed of each output port (A, B, C), degrees per second.
    shaft_deg_s: [f64; 3],
    /// The (left, right) bumper switches at `pose`, worked out when first asked: the input
    /// module samples them every other millisecond, and a sub-step changes the pose every one.
    contacts: Cell<Option<(bool, bool)>>,
    /// For each switch (left, right), the pose its faces were last worked out at and what
    /// they showed there ([`World::carried`]).
    switches: Cell<[Option<(Pose, Switch)>; 2]>,
    blocked: bool,
    /// The wheels are held (the `stall@MS` fault): they neither turn nor move the body.
    jammed: bool,
    rng: ChaCha8Rng,
    /// What the physics derives from `pose`, kept in step with it (boxed: a sub-step swaps
    /// it with `next`, and moving a pointer is cheaper than moving the outline).
    around: Box<Around>,
    /// A second [`Around`] for the pose a sub-step moves to, swapped in when it does (its
    /// buffer is reused, so a step allocates nothing). `None` only during a sub-step.
    next: Option<Box<Around>>,
    /// The motor lag factors `exp(-h / tau)` already computed, by the bits of `-h / tau`.
    lag: [(u64, f64); 3],
    /// [`World::spin_constants`] for the inputs they were worked out from: the same pass
    /// after pass while power, brakes, battery and blocking stay, and their divisions were
    /// most of a sub-step's motor arithmetic.
    spin: Option<(SpinKey, WheelConstants)>,
    /// The rolling limits' buffer, reused from sub-step to sub-step.
    limits: Vec<Limit>,
    /// For each wall, the separating axis ([`separating_axis`]) that last kept the body off
    /// it, tried first the next time: only a hint, it changes how soon the answer comes, not
    /// the answer.
    separated_by: Vec<Cell<usize>>,
}

/// Each wheel's (right, left) target shaft speed and lag factor; `None` for a wheel on no
/// output port.
type WheelConstants = [Option<(f64, f64)>; 2];

/// What [`World::spin_constants`] depend on besides the robot's fixed config.
///
/// Packed in two words, the bits of `h` and then the PWMs, brakes, battery and blocking each
/// in bits of their own: every millisecond compares them, and two words compare in two
/// instructions where the fields took some thirty.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SpinKey {
    h: u64,
    inputs: u64,
}

impl SpinKey {
    fn new(h: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16, blocked: bool) -> SpinKey {
        let [a, b, c] = pwm.map(|p| u64::from(p.to_le_bytes()[0]));
        let [x, y, z] = brake.map(u64::from);
        SpinKey {
            h: h.to_bits(),
            inputs: a
                | b << 8
                | c << 16
                | x << 24
                | y << 25
                | z << 26
                | u64::from(battery_mv) << 32
                | u64::from(blocked) << 48,
        }
    }
}

/// What working out a switch's faces at one pose found ([`World::carried`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Switch {
    /// Pressed, by a wall this far (at most) from a face.
    Pressed(f64),
    /// Not pressed: every wall is at least this far from both faces.
    Clear(f64),
}

/// `low` lowered to `d`: the smaller, and NaN from either on (so that a NaN distance is
/// never passed over as `f64::min` would).
fn at_most(low: f64, d: f64) -> f64 {
    if d < low || d.is_nan() {
        d
    } else {
        low
    }
}

/// One ultrasonic ping: its random draws and the pose it was taken at
/// ([`World::sonar_take`]), all its reading ([`World::sonar_reading`]) depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SonarPing {
    pose: Pose,
    lost: f64,
    far_lost: f64,
    noise: f64,
}

/// What the physics derives from one pose, computed once per pose rather than once per
/// question: the walls near the body, the heading's sine and cosine, the outline, whether it
/// overlaps a wall. The same functions of the same numbers give the same bits, so reusing
/// them changes nothing but the time.
#[derive(Debug, Clone, Default)]
struct Around {
    /// Indices into `World::segments` of the walls [`World::near`] yields for the pose, in
    /// order (the order of the rolling limits depends on it).
    near: Vec<usize>,
    /// `fmath::sin_cos(heading)` and the body outline, when a wall is near (nothing asks for
    /// them otherwise).
    shape: Option<((f64, f64), [Vec2; 6])>,
    /// Whether the body overlaps a wall at the pose.
    overlaps: bool,
    /// A point and a distance every wall is at least as far from, with the pose's axle
    /// centre well inside that wall-free disc (by the body's reach + 0.5 cm and a
    /// micrometre). Carried from pose to pose while the robot stays in the disc, it answers
    /// "no wall in reach" with one distance instead of a test per wall.
    clear: Option<(Vec2, f64)>,
    /// Whether the axle centre is inside the arena boundary, when known.
    inside: Option<bool>,
    /// A point, and in index order the walls within the body's reach + 0.5 cm +
    /// [`CANDIDATE_SLACK_CM`] of it. While the axle centre stays within the slack of that
    /// point (less a micrometre), every wall in reach is among them, so the reach test runs
    /// over these few rather than every wall, and yields the same walls in the same order.
    /// Carried from pose to pose like `clear`.
    candidates_at: Option<Vec2>,
    candidates: Vec<usize>,
    /// A heading and the bounding box, about the axle centre, of the body outline turned to
    /// it (`lo`, `hi`). Turned to any other heading `h` the outline stays within that box
    /// grown by the body's reach times `|h - heading|` (no point of it moves farther than
    /// its arc), which can show that no wall is near without `h`'s sine and cosine. Not
    /// tied to a pose: carried from pose to pose, renewed whenever the sine and cosine are
    /// worked out.
    turned: Option<(f64, Vec2, Vec2)>,
    /// When `turned`'s box showed no wall near: the candidates' point, the pose's axle
    /// centre and heading, and how much farther than the margin every candidate wall's box
    /// was from that box (moved and grown to the pose). Carried from pose to pose with the
    /// same candidates and `turned` (`World::box_still_clear`).
    box_clear: Option<(Vec2, Vec2, f64, f64)>,
}

/// How far the robot may move from where its wall candidates were gathered, cm.
const CANDIDATE_SLACK_CM: f64 = 2.0;

/// The length of `v` when it is under [`ROLL_MARGIN_CM`]. Most body/wall pairs are farther
/// apart, and for them the square root is skipped: the squared length is `v.len()`'s radicand
/// bit for bit, and a correctly rounded square root of at least `ROLL_MARGIN_CM²` (0.25,
/// exact) is at least `ROLL_MARGIN_CM`, so the skipped pairs are exactly those `v.len() <
/// ROLL_MARGIN_CM` would refuse.
fn within_margin(v: Vec2) -> Option<f64> {
    let squared = v.x * v.x + v.y * v.y;
    // NaN goes on to `len`, which refuses it as before.
    if squared >= ROLL_MARGIN_CM * ROLL_MARGIN_CM {
        return None;
    }
    let d = v.len();
    (d < ROLL_MARGIN_CM).then_some(d)
}

/// The margin the clearance disc keeps beyond the arithmetic's rounding (1 µm), cm.
const CLEAR_SLACK_CM: f64 = 1e-4;

impl World {
    /// A world with the robot at the arena's start pose, motors at rest.
    pub fn new(arena: Arena, robot: RobotConfig, seed: u64) -> World {
        let body = Body::new(&robot);
        let segments = arena.segments();
        let segments_len = segments.len();
        let outline = arena.outline();
        let pose = arena.start;
        let mut w = World {
            arena,
            robot,
            body,
            segments,
            outline,
            pose,
            shaft_deg_s: [0.0; 3],
            contacts: Cell::new(None),
            switches: Cell::new([None; 2]),
            blocked: false,
            jammed: false,
            rng: ChaCha8Rng::seed_from_u64(seed),
            around: Box::default(),
            next: Some(Box::default()),
            lag: [(f64::NAN.to_bits(), f64::NAN); 3],
            spin: None,
            limits: Vec::new(),
            separated_by: vec![Cell::new(0); segments_len],
        };
        w.refresh_around();
        w
    }

    /// Load an arena by name (`scenario-a`, …) or path and put the robot at its start.
    /// Fails if the file is bad or the robot's body does not fit at the start pose.
    pub fn load(
        world_name_or_path: &str,
        robot: RobotConfig,
        seed: u64,
    ) -> Result<World, WorldError> {
        let arena = Arena::load(world_name_or_path)?;
        let w = World::new(arena, robot, seed);
        if w.overlaps(w.pose) {
            return Err(WorldError::StartBlocked {
                world: w.arena.name.clone(),
                pose: w.pose,
            });
        }
        Ok(w)
    }

    /// Advance physics by `dt_s` seconds (the firmware calls it with 0.001). `pwm[p]` is the
    /// applied PWM −100..=100 of output port p (A, B, C), `brake[p]` whether its off phase
    /// brakes (true) or floats (false). Returns the shaft rotation of each output during this
    /// tick, in degrees (fractional; the caller accumulates whole-degree tacho counts).
    /// A port with no wheel attached returns 0. A non-finite or non-positive `dt_s` does
    /// nothing; more than 10 s is cut to 10 s.
    pub fn step(&mut self, dt_s: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16) -> [f64; 3] {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return [0.0; 3];
        }
        if dt_s <= MAX_SUBSTEP_S {
            // One sub-step of `dt_s` (what the division below gives: n = 1, h = dt_s), and
            // what the firmware asks every millisecond. `0.0 + d` is the loop's sum from
            // zero, kept so a -0.0 turn still comes out as +0.0.
            // Written out: `array::map` here cost more than the sub-step's own bookkeeping.
            let [a, b, c] = self.substep(dt_s, pwm, brake, battery_mv);
            return [0.0 + a, 0.0 + b, 0.0 + c];
        }
        let dt = dt_s.min(MAX_STEP_S);
        let n = (dt / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt / n;
        let mut turned = [0.0; 3];
        // `n` is at most MAX_STEP_S / MAX_SUBSTEP_S = 5000, so the cast is exact.
        for _ in 0..(n as u32) {
            let d = self.substep(h, pwm, brake, battery_mv);
            for (t, d) in turned.iter_mut().zip(d) {
                *t += d;
            }
        }
        turned
    }

    fn substep(&mut self, h: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16) -> [f64; 3] {
        let turned = self.spin_motors(h, pwm, brake, battery_mv);
        let p = self.robot.ports;
        let deg_to_cm = self.body.deg_to_cm;
        let right = turned
            .get(usize::from(p.right_wheel))
            .copied()
            .unwrap_or(0.0)
            * deg_to_cm;
        let left = turned
            .get(usize::from(p.left_wheel))
            .copied()
            .unwrap_or(0.0)
            * deg_to_cm;
        let wanted = self.rolled(right, left, 0.0);
        let mut next = self.next.take().unwrap_or_default();
        let mut limits = std::mem::take(&mut self.limits);
        let rolled = self.roll(right, left, wanted, &mut next, &mut limits);
        self.limits = limits;
        let (got, collided) = match rolled {
            Some(rolled) => rolled,
            None => {
                let (p, c) = self.unstick(wanted);
                self.fill_around(p, &mut next);
                (p, c)
            }
        };
        // How far the walls held the body back, worked out only when one was in the way (the
        // same pure arithmetic as before; without a collision the body is not blocked).
        self.blocked = collided && {
            let asked = (right + left).abs() / 2.0
                + ((right - left) / self.robot.geometry.track_cm).abs() * self.body.reach;
            let missed = got.position().minus(wanted.position()).len()
                + wrap_angle(got.heading_rad - wanted.heading_rad).abs() * self.body.reach;
            asked > 1e-12 && missed > 0.25 * asked
        };
        self.pose = got;
        self.next = Some(std::mem::replace(&mut self.around, next));
        self.contacts.set(None);
        turned
    }

    /// Recompute `around` for the current pose (after the pose was set from outside).
    fn refresh_around(&mut self) {
        let mut a = self.next.take().unwrap_or_default();
        self.fill_around(self.pose, &mut a);
        self.next = Some(std::mem::replace(&mut self.around, a));
        self.contacts.set(None);
    }

    /// Fill `out` for `pose`: the near walls, and when there are any the heading's sine and
    /// cosine, the outline and whether it overlaps one of them.
    ///
    /// Kept small enough to be compiled in place: most poses lie in the wall-free disc
    /// (`Around::clear`) of the pose before, and for them the answer is that disc and
    /// nothing near, without the call into the rest.
    #[inline]
    fn fill_around(&self, pose: Pose, out: &mut Around) {
        out.near.clear();
        out.shape = None;
        out.overlaps = false;
        out.inside = None;
        out.turned = self.around.turned;
        out.clear = self
            .around
            .clear
            .filter(|&disc| self.in_clear_disc(pose, disc));
        if out.clear.is_some() {
            out.candidates_at = None;
            out.box_clear = None;
            return;
        }
        self.fill_walls(pose, out);
    }

    /// The rest of [`Self::fill_around`], for a pose outside the disc carried from the pose
    /// before: the near walls and whether the body overlaps one.
    #[inline(never)]
    fn fill_walls(&self, pose: Pose, out: &mut Around) {
        self.fill_near(pose, out);
        out.overlaps = self.overlaps_around(out);
    }

    /// Whether every wall is more than the body's reach + 0.5 cm (by the slack) from `pose`'s
    /// axle centre, by a wall-free disc: every wall is at least `d` from `a`, so `within(at,
    /// r)` would say no to each.
    fn in_clear_disc(&self, pose: Pose, (a, d): (Vec2, f64)) -> bool {
        let r = self.body.reach + 0.5;
        pose.position().minus(a).len() + r + CLEAR_SLACK_CM < d
    }

    /// Whether `pose` (which `next` was filled for) has its centre inside the boundary; for
    /// a move from the current pose where neither body overlaps a wall. When both poses lie
    /// in the same wall-free disc, the straight move between them crosses no boundary edge,
    /// and each is farther from every edge than the even-odd test's rounding could matter:
    /// the answer is the current pose's. It is also when the move is shorter than
    /// [`Self::short_move`]'s bound.
    fn inside_after(&self, pose: Pose, next: &Around) -> bool {
        let same_disc = match (self.around.clear, next.clear) {
            (Some((a, d)), Some((b, e))) => {
                a.x.to_bits() == b.x.to_bits()
                    && a.y.to_bits() == b.y.to_bits()
                    && d.to_bits() == e.to_bits()
            }
            _ => false,
        };
        match self.around.inside {
            Some(known) if same_disc || self.short_move(pose) => known,
            _ => self.inside(pose),
        }
    }

    /// Whether the axle centre moves from the current pose to `pose` by less than its
    /// distance to any wall. With neither body overlapping a wall, each centre is at least
    /// the body's inset from every wall the overlap test looked at (less its 1e-9 tolerance)
    /// and at least [`ROLL_MARGIN_CM`] from every other: a shorter straight move crosses no
    /// boundary edge, and both centres are too far from every edge for the even-odd test's
    /// rounding to matter, so the boundary test would answer as for the current pose.
    fn short_move(&self, pose: Pose) -> bool {
        let moved = pose.position().minus(self.pose.position()).len();
        moved + CLEAR_SLACK_CM < self.body.inset.min(ROLL_MARGIN_CM)
    }

    /// [`Self::fill_around`] for a pose outside the disc carried from the pose before, without
    /// the overlap test (`overlaps` is left false).
    ///
    /// A wall counts as near when its bounding box comes within [`ROLL_MARGIN_CM`] (or the
    /// press tolerance, if larger) of the body outline's, plus a micrometre: every question
    /// asked of the near walls (overlap, rolling limits closer than the margin, contacts
    /// within the tolerance) has the answer "no" for any other wall, by far more than the
    /// arithmetic's rounding, so leaving those out changes no result. Walls out of the
    /// body's reach are dropped first, before any trigonometry, and when a box known to hold
    /// the outline's ([`Self::turned_box`]) is clear of the rest there is none.
    fn fill_near(&self, pose: Pose, out: &mut Around) {
        let at = pose.position();
        let r = self.body.reach + 0.5;
        let still = |p: Vec2| at.minus(p).len() + CLEAR_SLACK_CM < CANDIDATE_SLACK_CM;
        let same = |a: Option<Vec2>, p: Vec2| {
            a.is_some_and(|a| a.x.to_bits() == p.x.to_bits() && a.y.to_bits() == p.y.to_bits())
        };
        match self.around.candidates_at.filter(|&p| still(p)) {
            // The walls gathered at a point are a function of the point: `out` (the spare,
            // most often the pose before last) already holds this list when it holds the
            // same point, and copying it again would change nothing.
            Some(p) if same(out.candidates_at, p) => {}
            Some(p) => {
                out.candidates_at = Some(p);
                out.candidates.clear();
                out.candidates.extend_from_slice(&self.around.candidates);
            }
            None => {
                let wide = r + CANDIDATE_SLACK_CM;
                out.candidates_at = Some(at);
                out.candidates.clear();
                out.candidates.extend(
                    (0..self.segments.len()).filter(|&i| self.segments[i].within(at, wide)),
                );
            }
        }
        if let Some(clear) = self.around.box_clear {
            if same(out.candidates_at, clear.0) && self.box_still_clear(pose, clear) {
                out.box_clear = Some(clear);
                return;
            }
        }
        out.box_clear = None;
        // The walls in reach, gathered in `near` (in order) and narrowed to the near ones.
        let segments = &self.segments;
        out.near.extend(
            out.candidates
                .iter()
                .copied()
                .filter(|&i| segments[i].within(at, r)),
        );
        if out.near.is_empty() {
            // Clear of every wall: a new disc around here for the poses to come.
            let d = self
                .segments
                .iter()
                .map(|s| s.distance(at))
                .fold(f64::INFINITY, f64::min);
            out.clear = Some((at, d)).filter(|&disc| self.in_clear_disc(pose, disc));
            return;
        }
        let m = ROLL_MARGIN_CM.max(self.robot.geometry.press_tolerance_cm) + 1e-4;
        if let Some((lo, hi)) = self.turned_box(pose, out.turned) {
            if !out.near.iter().any(|&i| segments[i].box_near(lo, hi, m)) {
                out.near.clear();
                let room = out
                    .candidates
                    .iter()
                    .map(|&i| segments[i].box_gap(lo, hi) - m)
                    .fold(f64::INFINITY, at_most);
                out.box_clear = out.candidates_at.map(|p| (p, at, pose.heading_rad, room));
                return;
            }
        }
        let (s, c) = fmath::sin_cos(pose.heading_rad);
        let turned = self.body.outline.map(|p| p.rotate(c, s));
        let (turned_lo, turned_hi) = bounding_box(&turned);
        out.turned = Some((pose.heading_rad, turned_lo, turned_hi));
        let poly = turned.map(|p| at.plus(p));
        // The outline's box, from the turned one: rounding is monotone, so the smallest of
        // `at.x + q.x` is `at.x` plus the smallest `q.x` (and so on), but perhaps for a zero's
        // sign, which no comparison below sees; a NaN position leaves every wall out either way.
        let (lo, hi) = (at.plus(turned_lo), at.plus(turned_hi));
        out.near.retain(|&i| segments[i].box_near(lo, hi, m));
        if !out.near.is_empty() {
            out.shape = Some(((s, c), poly));
        }
    }

    /// Whether `turned`'s box, moved and grown to `pose`, is still more than the margin from
    /// every candidate wall's box, as it was by `room` at the centre `from` and heading
    /// `heading` ([`Around::box_clear`]): then no near wall passes the box test, and
    /// `fill_near` would find none near. Moved and grown, that box's sides move by no more
    /// than the larger of the centre's moves along the axes plus the reach times the heading
    /// change (the growth is the reach times the change from `turned`'s heading), which a
    /// micrometre short of `room` keeps every box farther than the margin (the near walls are
    /// among the candidates, gathered at the same point). A NaN says no.
    fn box_still_clear(
        &self,
        pose: Pose,
        (_, from, heading, room): (Vec2, Vec2, f64, f64),
    ) -> bool {
        let d = pose.position().minus(from);
        // Both moves rather than the larger: no smaller, and a NaN stays NaN.
        let shift = d.x.abs() + d.y.abs();
        shift + self.body.reach * (pose.heading_rad - heading).abs() + CLEAR_SLACK_CM < room
    }

    /// A box the body outline's bounding box at `pose` lies in, by more than a micrometre on
    /// every side, from `turned` ([`Around::turned`]); `None` without one. Each outline
    /// point turned to the pose's heading is within the reach times the heading change of
    /// where it is turned to `turned`'s (an arc is no shorter than its chord); the rounding
    /// of the turned points, their box and this sum is far below the micrometre. So a wall
    /// whose box is more than the margin away from this box is more than the margin away
    /// from the outline's: not near. A non-finite heading gives a NaN box, near no wall, as
    /// the exact test finds for the NaN outline that heading gives.
    fn turned_box(&self, pose: Pose, turned: Option<(f64, Vec2, Vec2)>) -> Option<(Vec2, Vec2)> {
        let (heading, lo, hi) = turned?;
        let grow = self.body.reach * (pose.heading_rad - heading).abs() + CLEAR_SLACK_CM;
        let at = pose.position();
        Some((
            at.plus(lo).minus(Vec2::new(grow, grow)),
            at.plus(hi).plus(Vec2::new(grow, grow)),
        ))
    }

    /// [`Self::overlaps`] for the pose `a` was filled for: `polygon_segment_overlap` is
    /// `Some` exactly when no axis separates, and the hints only reorder the axes tried.
    fn overlaps_around(&self, a: &Around) -> bool {
        let Some((_, poly)) = &a.shape else {
            return false;
        };
        a.near.iter().any(|&i| {
            let hint = &self.separated_by[i];
            match separating_axis(poly, &self.segments[i], hint.get()) {
                Some(axis) => {
                    hint.set(axis);
                    false
                }
                None => true,
            }
        })
    }

    /// Update each wheel motor's speed and return its rotation over `h` seconds.
    fn spin_motors(&mut self, h: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16) -> [f64; 3] {
        let key = SpinKey::new(h, pwm, brake, battery_mv, self.blocked);
        let consts = match self.spin {
            Some((k, c)) if k == key => c,
            _ => {
                let c = self.spin_constants(h, pwm, brake, battery_mv);
                self.spin = Some((key, c));
                c
            }
        };
        let p = self.robot.ports;
        let mut turned = [0.0; 3];
        for (port, c) in [p.right_wheel, p.left_wheel].into_iter().zip(consts) {
            let i = usize::from(port);
            let (Some(w), Some((target, lag))) = (self.shaft_deg_s.get_mut(i), c) else {
                continue;
            };
            let next = target + (*w - target) * lag;
            let next = if next.is_finite() && !self.jammed {
                next
            } else {
                0.0
            };
            turned[i] = (*w + next) / 2.0 * h;
            *w = next;
        }
        turned
    }

    /// Each wheel's (right, left) target shaft speed and lag factor over `h` seconds.
    #[inline(never)]
    fn spin_constants(
        &mut self,
        h: f64,
        pwm: [i8; 3],
        brake: [bool; 3],
        battery_mv: u16,
    ) -> WheelConstants {
        let m = &self.robot.motor;
        let p = self.robot.ports;
        let battery = (f64::from(battery_mv) / m.nominal_battery_mv).min(2.0);
        // The thesis saw more drift on a low battery: the bias grows as the voltage falls.
        let drift = (m.drift_bias / battery.max(0.25)).min(0.5);
        let load = if self.blocked {
            m.blocked_speed_factor
        } else {
            1.0
        };
        let cache = &mut self.lag;
        let mut lag = |x: f64| cached_exp(cache, x);
        [(p.right_wheel, 1.0 - drift), (p.left_wheel, 1.0)].map(|(port, gain)| {
            let i = usize::from(port);
            let (Some(&power), Some(&brakes)) = (pwm.get(i), brake.get(i)) else {
                return None;
            };
            let power = f64::from(power.clamp(-100, 100)) / 100.0;
            let target = power * m.max_speed_deg_s * battery * gain * load;
            let tau = if power != 0.0 {
                m.time_constant_s
            } else if brakes {
                m.brake_time_constant_s
            } else {
                m.float_time_constant_s
            };
            // A config built in code skips the TOML checks; keep even a nonsensical one finite.
            Some((target, lag(-h / tau.max(1e-6))))
        })
    }

    /// Move the body by rolling its wheels `right` and `left` cm along the floor, or as near
    /// to that as the walls allow; `true` if a wall was in the way. `None` if the body is
    /// wedged or already in a wall, for [`World::unstick`] to sort out.
    ///
    /// A differential drive moves without skidding sideways by any pair of wheel travels
    /// (r, l): the body turns about a point on its axle line. Walls near the body are linear
    /// limits on (r, l, sideways skid) over one short sub-step, and the body takes the allowed
    /// motion nearest to the wanted (right, left, 0), skid weighted by `geometry.skid_cost`;
    /// the wheels slip (tacho turning, floor not) by the difference. So a bumper corner pinned
    /// against a wall makes the robot pivot about its other wheel and square up, and a spin
    /// whose leading corner meets a wall backs the robot off along it rather than through it.
    ///
    /// `wanted` is `self.rolled(right, left, 0.0)`, the pose when no wall limits the motion;
    /// `next` is filled for the pose moved to.
    /// `limits` is a buffer for the rolling limits (kept between sub-steps, so it is not
    /// allocated every time).
    fn roll(
        &self,
        right: f64,
        left: f64,
        wanted: Pose,
        next: &mut Around,
        limits: &mut Vec<Limit>,
    ) -> Option<(Pose, bool)> {
        if self.around.overlaps {
            return None;
        }
        self.rolling_limits(limits);
        let (got, collided) = if limits.is_empty() {
            // No wall near (most sub-steps): every limit of none holds, so `nearest_allowed`
            // would give the wanted motion itself, bit for bit, that is `wanted` and no
            // collision (each difference below is a zero, or NaN for a non-finite travel,
            // and neither sum is above 1e-9).
            (wanted, false)
        } else {
            self.limited(right, left, wanted, limits)?
        };
        self.fill_around(got, next);
        if next.overlaps {
            return None;
        }
        let inside = self.inside_after(got, next);
        next.inside = Some(inside);
        if !inside {
            return None;
        }
        Some((got, collided))
    }

    /// The pose [`Self::roll`] moves to under `limits`, and whether they held the motion
    /// back; `None` if they contradict each other (wedged).
    fn limited(
        &self,
        right: f64,
        left: f64,
        wanted: Pose,
        limits: &[Limit],
    ) -> Option<(Pose, bool)> {
        let [r, l, skid] = nearest_allowed(limits, [right, left, 0.0])?;
        let unlimited = r.to_bits() == right.to_bits()
            && l.to_bits() == left.to_bits()
            && skid.to_bits() == 0.0f64.to_bits();
        // The same arithmetic on the same numbers as `wanted`: skip it.
        let got = if unlimited {
            wanted
        } else {
            self.rolled(r, l, skid / self.skid_scale())
        };
        let collided = (r - right).abs() + (l - left).abs() + skid.abs() > 1e-9;
        Some((got, collided))
    }

    /// Sideways skid is weighted by `geometry.skid_cost` against wheel slip: the motion's
    /// third coordinate is the skid times the square root of that cost.
    fn skid_scale(&self) -> f64 {
        self.body.skid_scale
    }

    /// The pose after the wheels roll `r` and `l` cm and the body skids `side` cm to its left.
    fn rolled(&self, r: f64, l: f64, side: f64) -> Pose {
        let ds = (r + l) / 2.0;
        let dth = (r - l) / self.robot.geometry.track_cm;
        let mid = self.pose.heading_rad + dth / 2.0;
        // One argument reduction for both: `sin_cos` gives the bits `sin` and `cos` give
        // (the same musl kernels; checked on 60 million arguments, tiny to huge).
        let (sin, cos) = fmath::sin_cos(mid);
        Pose::new(
            self.pose.x_cm + ds * cos - side * sin,
            self.pose.y_cm + ds * sin + side * cos,
            self.pose.heading_rad + dth,
        )
    }

    /// Each body/wall pair closer than [`ROLL_MARGIN_CM`] as a limit `a·(r, l, skid) <= b` on
    /// the sub-step's motion: the body point may approach the wall by at most its gap (less a
    /// hair of clearance; a point already nearer must back away). Pairs are body corners
    /// against wall segments and wall corners against body edges.
    fn rolling_limits(&self, limits: &mut Vec<Limit>) {
        limits.clear();
        let Some(((s, c), poly)) = self.around.shape else {
            // No wall near: no limit.
            return;
        };
        self.near_limits((s, c), poly, limits);
    }

    /// [`Self::rolling_limits`] with a wall near the body (sine and cosine of the heading,
    /// outline).
    #[inline(never)]
    fn near_limits(&self, (s, c): (f64, f64), poly: [Vec2; 6], limits: &mut Vec<Limit>) {
        let centre = self.pose.position();
        let ahead = Vec2::new(c, s);
        let leftward = ahead.perp();
        let track = self.robot.geometry.track_cm;
        let skid_scale = self.skid_scale();
        // `body` moves; `away` is the unit direction from the wall to it, `gap` their distance.
        let mut limit = |body: Vec2, away: Vec2, gap: f64| {
            let swing = body.minus(centre).perp().dot(away) / track;
            let along = ahead.dot(away) / 2.0;
            let sideways = leftward.dot(away) / skid_scale;
            limits.push((
                [-(along + swing), -(along - swing), -sideways],
                gap - ROLL_CLEARANCE_CM,
            ));
        };
        // A point farther than this outside a box, on either axis, is farther than
        // [`ROLL_MARGIN_CM`] from anything in the box: `within_margin` would refuse the pair
        // (the nearest point's rounding is far below the micrometre of slack), so the pair
        // is skipped before working it out.
        let m = ROLL_MARGIN_CM + CLEAR_SLACK_CM;
        let outside = |p: Vec2, lo: Vec2, hi: Vec2| {
            p.x < lo.x - m || p.x > hi.x + m || p.y < lo.y - m || p.y > hi.y + m
        };
        let (body_lo, body_hi) = bounding_box(&poly);
        // The body's edges, each made once for every wall endpoint rather than once per
        // endpoint, and only when an endpoint is near its box.
        let mut edges: [Option<Option<Segment>>; 6] = [None; 6];
        for seg in self.around.near.iter().map(|&i| &self.segments[i]) {
            for &v in &poly {
                if outside(v, seg.lo, seg.hi) {
                    continue;
                }
                let q = seg.closest(v);
                let Some(d) = within_margin(v.minus(q)) else {
                    continue;
                };
                let away = if d > 1e-9 {
                    v.minus(q).scale(1.0 / d)
                } else {
                    toward(seg.normal, centre.minus(q))
                };
                limit(v, away, d);
            }
            for q in [seg.a, seg.b] {
                if outside(q, body_lo, body_hi) {
                    continue;
                }
                for (i, edge) in edges.iter_mut().enumerate() {
                    let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
                    // An endpoint this far outside the edge's box is farther than the margin
                    // from the edge, as a corner is from a wall above: the pair is skipped.
                    let (lo, hi) = bounding_box(&[a, b]);
                    if outside(q, lo, hi) {
                        continue;
                    }
                    let Some(edge) = edge.get_or_insert_with(|| Segment::new(a, b)) else {
                        continue;
                    };
                    let p = edge.closest(q);
                    if let Some(d) = within_margin(p.minus(q)) {
                        // Touching: the body lies to the left of its counter-clockwise edges.
                        let away = if d > 1e-9 {
                            p.minus(q).scale(1.0 / d)
                        } else {
                            edge.normal
                        };
                        limit(p, away, d);
                    }
                }
            }
        }
    }

    /// The way out when rolling cannot move the body: it was put into a wall (`set_pose`) or
    /// is wedged. Push the wanted pose straight out of the walls, else keep the current pose
    /// (the wheels just slip); `true` as a wall was in the way.
    #[inline(never)]
    fn unstick(&self, wanted: Pose) -> (Pose, bool) {
        if let Some(p) = self.push_out(wanted) {
            return (p, true);
        }
        if self.overlaps(self.pose) && self.inside(wanted) {
            // Set into a wall and wedged: take the move as is rather than freeze.
            return (wanted, true);
        }
        (self.pose, true)
    }

    /// Push the body at `pose` out of every wall it overlaps; `None` if that does not settle.
    fn push_out(&self, mut pose: Pose) -> Option<Pose> {
        for _ in 0..RESOLVE_PASSES {
            let mut pushed = false;
            let mut poly = self.outline_at(pose);
            for seg in &self.segments {
                if !seg.within(pose.position(), self.body.reach + 0.01) {
                    continue;
                }
                if let Some(o) = polygon_segment_overlap(&poly, seg) {
                    pose.x_cm += o.push.x;
                    pose.y_cm += o.push.y;
                    poly = self.outline_at(pose);
                    pushed = true;
                }
            }
            if !pushed {
                return self.inside(pose).then_some(pose);
            }
        }
        None
    }

    fn inside(&self, pose: Pose) -> bool {
        pose.is_finite() && point_in_polygon(pose.position(), &self.outline)
    }

    /// Whether the body currently overlaps a wall (only after a [`World::set_pose`] into one;
    /// stepping never makes it overlap).
    pub fn body_overlaps_wall(&self) -> bool {
        self.overlaps(self.pose)
    }

    /// Whether the body at `pose` overlaps any wall.
    fn overlaps(&self, pose: Pose) -> bool {
        let poly = self.outline_at(pose);
        self.near(pose)
            .any(|seg| polygon_segment_overlap(&poly, seg).is_some())
    }

    fn near(&self, pose: Pose) -> impl Iterator<Item = &Segment> {
        let c = pose.position();
        let r = self.body.reach + 0.5;
        self.segments.iter().filter(move |s| s.within(c, r))
    }

    fn outline_at(&self, pose: Pose) -> [Vec2; 6] {
        let (s, c) = fmath::sin_cos(pose.heading_rad);
        let at = pose.position();
        self.body.outline.map(|p| at.plus(p.rotate(c, s)))
    }

    /// The (left, right) bumper switches at the current pose, worked out once per pose.
    fn contacts(&self) -> (bool, bool) {
        if let Some(known) = self.contacts.get() {
            return known;
        }
        let now = self.work_out_contacts();
        self.contacts.set(Some(now));
        now
    }

    /// The bumper switches at the current pose (`around` must be filled for it).
    fn work_out_contacts(&self) -> (bool, bool) {
        let Some(((s, c), poly)) = &self.around.shape else {
            // No wall within reach of the body: nothing presses either switch.
            return (false, false);
        };
        let (s, c) = (*s, *c);
        let tol = self.robot.geometry.press_tolerance_cm;
        if self.body.faces_in_front && self.front_clear(poly, tol) {
            return (false, false);
        }
        let at = self.pose.position();
        let mut switches = self.switches.get();
        let mut pressed = |side: usize, faces: [(Vec2, Vec2); 2]| {
            if let Some(known) = switches[side].and_then(|(p, sw)| self.carried(p, sw, tol)) {
                return known;
            }
            let sw = self.work_out_switch(faces, at, (s, c), tol);
            switches[side] = Some((self.pose, sw));
            matches!(sw, Switch::Pressed(_))
        };
        let now = (
            pressed(0, self.body.left_contact),
            pressed(1, self.body.right_contact),
        );
        self.switches.set(switches);
        now
    }

    /// One switch's faces at the current pose (placed by `at` and the heading's sine and
    /// cosine): pressed when a near wall that passes a face's box test is within `tol` of
    /// it, with how far, else how far at least every wall is from both faces.
    fn work_out_switch(
        &self,
        faces: [(Vec2, Vec2); 2],
        at: Vec2,
        (s, c): (f64, f64),
        tol: f64,
    ) -> Switch {
        // A wall not near is outside the disc of the body's reach + 0.5 cm about the axle,
        // or its box is more than the margin from the outline's, which holds the faces
        // (`Body::holds_contacts`): farther than this from every face.
        let mut clear = (self.body.reach + ROLL_MARGIN_CM - self.body.face_reach)
            .min(ROLL_MARGIN_CM.max(tol) + 1e-4);
        for (a, b) in faces {
            let a = at.plus(a.rotate(c, s));
            let b = at.plus(b.rotate(c, s));
            let (lo, hi) = bounding_box(&[a, b]);
            // Made only when a wall passes the box test.
            let mut face = None;
            for wall in self.around.near.iter().map(|&i| &self.segments[i]) {
                // A wall whose bounding box is farther than `tol` from the face's cannot be
                // within `tol` of it (by far more than the distance's rounding): skipped,
                // but for the boxes' distance, which it is at least as far.
                if !wall.box_near(lo, hi, tol + CLEAR_SLACK_CM) {
                    clear = at_most(clear, wall.box_gap(lo, hi));
                    continue;
                }
                let near = match face.get_or_insert_with(|| Segment::new(a, b)) {
                    Some(face) => segment_near(face, wall, tol),
                    None => {
                        let d = wall.distance(a);
                        if d <= tol {
                            Ok(d)
                        } else {
                            Err(d)
                        }
                    }
                };
                match near {
                    Ok(d) => return Switch::Pressed(d),
                    Err(d) => clear = at_most(clear, d),
                }
            }
        }
        Switch::Clear(clear)
    }

    /// What a switch worked out at pose `at` ([`Self::work_out_switch`]) is at the current
    /// pose for sure, without working its faces out again; `None` when that is not sure.
    ///
    /// From `at` to here no point of a face moves farther than the axle centre's move plus
    /// [`Body::face_reach`] times the heading change (an arc is no shorter than its chord),
    /// so each wall's distance from the faces changed by no more (walls never move). A wall
    /// that pressed the switch, still short of `tol` by a micrometre after that (far beyond
    /// the rounding of the distances and the faces' placing), is within `tol` of a face as
    /// worked out here, passes its box test and is among the near walls
    /// ([`Body::holds_contacts`]): working the faces out would find the switch pressed. With
    /// every wall that far beyond `tol` instead, none is within it: not pressed. A NaN
    /// anywhere says neither, and the faces are worked out.
    fn carried(&self, at: Pose, sw: Switch, tol: f64) -> Option<bool> {
        if !self.body.holds_contacts {
            return None;
        }
        let moved = self.pose.position().minus(at.position()).len()
            + self.body.face_reach * (self.pose.heading_rad - at.heading_rad).abs();
        match sw {
            Switch::Pressed(d) => (d + moved + CLEAR_SLACK_CM < tol).then_some(true),
            Switch::Clear(d) => (tol + moved + CLEAR_SLACK_CM < d).then_some(false),
        }
    }

    /// Whether no near wall's box comes within `tol` and two micrometres of the box of
    /// outline corners 1 to 4 (`poly` at the current pose). With `Body::faces_in_front` that
    /// box holds every contact face, to far less than a micrometre of the turning's
    /// rounding, so no wall would pass a face's own box test (`tol` and one micrometre):
    /// neither switch is pressed.
    fn front_clear(&self, poly: &[Vec2; 6], tol: f64) -> bool {
        let (lo, hi) = bounding_box(&poly[1..5]);
        let m = tol + 2.0 * CLEAR_SLACK_CM;
        !self
            .around
            .near
            .iter()
            .map(|&i| &self.segments[i])
            .any(|s| s.box_near(lo, hi, m))
    }

    /// Raw A/D reading 0..=1023 of input port p: touch sensors about 183 pressed and 1023
    /// released; 1023 when nothing analog is attached (including the sonar's port).
    #[inline]
    pub fn analog_raw(&self, port: u8) -> u16 {
        let p = self.robot.ports;
        let t = self.robot.touch;
        let pressed = if port == p.left_bumper {
            self.contacts().0
        } else if port == p.right_bumper {
            self.contacts().1
        } else {
            return 1023;
        };
        if pressed {
            t.pressed_raw.min(1023)
        } else {
            t.released_raw.min(1023)
        }
    }

    /// A fresh ultrasonic measurement in cm from the sensor on input port p (255 = no echo),
    /// or `None` if there is no sonar on that port. Each call draws from the world's seeded
    /// random stream (noise, dropouts), so the same seed and calls give the same readings.
    pub fn sonar_ping(&mut self, port: u8) -> Option<u8> {
        let ping = self.sonar_take(port)?;
        Some(self.sonar_reading(&ping))
    }

    /// The first half of [`World::sonar_ping`]: draw the ping's random numbers and note the
    /// pose it is taken at, leaving the ray casting to [`World::sonar_reading`]. The reading
    /// depends on nothing else (walls and robot never change), so a caller can skip it for a
    /// ping nobody reads and get, for one that is read, the bits `sonar_ping` gave.
    pub fn sonar_take(&mut self, port: u8) -> Option<SonarPing> {
        if port != self.robot.ports.sonar {
            return None;
        }
        // Always draw the same three numbers so the stream does not depend on the geometry.
        let lost: f64 = self.rng.gen();
        let far_lost: f64 = self.rng.gen();
        let noise: f64 = self.rng.gen_range(-1.0..=1.0);
        Some(SonarPing {
            pose: self.pose,
            lost,
            far_lost,
            noise,
        })
    }

    /// The distance in cm (255 = no echo) a ping taken by [`World::sonar_take`] measured.
    pub fn sonar_reading(&self, ping: &SonarPing) -> u8 {
        let s = &self.robot.sonar;
        let Some(d) = self.sonar_true_cm_at(ping.pose) else {
            return 255;
        };
        if ping.lost < s.dropout_probability
            || (d > s.unreliable_from_cm && ping.far_lost < s.unreliable_dropout_probability)
        {
            return 255;
        }
        let v = (d + ping.noise * s.noise_cm).round().clamp(0.0, 254.0);
        // In 0..=254 after the clamp, so the cast is exact.
        v as u8
    }

    /// The noise-free distance the sonar would report: the nearest wall in its cone that
    /// faces it steeply enough and is within range, in cm from the transducers; `None` if
    /// no echo would come back.
    pub fn sonar_true_cm(&self) -> Option<f64> {
        self.sonar_true_cm_at(self.pose)
    }

    /// [`World::sonar_true_cm`] with the robot at `pose`.
    fn sonar_true_cm_at(&self, pose: Pose) -> Option<f64> {
        let s = &self.robot.sonar;
        let axis_angle = pose.heading_rad;
        // `sin_cos` gives the bits of `sin` and `cos` (see `rolled`) at half the cost; the
        // axis's serves `to_world`'s placing of the sensor and a ray along the axis too.
        let (sin, cos) = fmath::sin_cos(axis_angle);
        let origin = pose.position().plus(self.body.sonar.rotate(cos, sin));
        let axis = Vec2::new(cos, sin);
        let min_dot = fmath::sin(s.min_incidence_deg.to_radians());
        let half = s.half_angle_deg.to_radians();
        let rays = s.rays.max(1);
        let mut best: Option<f64> = None;
        for i in 0..rays {
            let offset = if rays == 1 {
                0.0
            } else {
                -half + 2.0 * half * f64::from(i) / f64::from(rays - 1)
            };
            let a = axis_angle + offset;
            let (sin, cos) = if a.to_bits() == axis_angle.to_bits() {
                (sin, cos)
            } else {
                fmath::sin_cos(a)
            };
            let dir = Vec2::new(cos, sin);
            let hit = self
                .segments
                .iter()
                .filter_map(|seg| ray_hit(origin, dir, seg).map(|t| (t, seg)))
                .min_by(|x, y| x.0.total_cmp(&y.0));
            let Some((t, seg)) = hit else { continue };
            // The wall nearest along this ray blocks it; it echoes only if not grazed.
            if axis.dot(seg.normal).abs() >= min_dot && t <= s.max_range_cm {
                best = Some(best.map_or(t, |b: f64| b.min(t)));
            }
        }
        best
    }

    /// Hold the wheels (or free them): a held wheel stops at once and stays still whatever
    /// power its motor gets, so its tacho stops and the body does not move. The `stall@MS`
    /// fault uses it; the motors still draw their PWM from the battery.
    pub fn set_jammed(&mut self, on: bool) {
        self.jammed = on;
    }

    /// True while the wheels are held ([`World::set_jammed`]).
    pub fn jammed(&self) -> bool {
        self.jammed
    }

    /// The robot's pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Put the robot somewhere (tests, resets). Non-finite parts keep their old value; a
    /// position outside the boundary is refused (the pose is left unchanged). The body is
    /// pushed out of walls on the next [`World::step`]. Motor speeds are kept.
    pub fn set_pose(&mut self, pose: Pose) {
        let next = Pose::new(
            if pose.x_cm.is_finite() {
                pose.x_cm
            } else {
                self.pose.x_cm
            },
            if pose.y_cm.is_finite() {
                pose.y_cm
            } else {
                self.pose.y_cm
            },
            if pose.heading_rad.is_finite() {
                pose.heading_rad
            } else {
                self.pose.heading_rad
            },
        );
        if self.inside(next) {
            self.pose = next;
        } else {
            tracing::warn!(?pose, "set_pose outside the arena boundary ignored");
        }
        self.blocked = false;
        self.refresh_around();
    }

    /// Back to the arena's start pose with the motors at rest.
    pub fn reset(&mut self) {
        self.shaft_deg_s = [0.0; 3];
        self.set_pose(self.arena.start);
    }

    /// Whether the (left, right) bumper contacts are pressed.
    pub fn bumpers(&self) -> (bool, bool) {
        self.contacts()
    }

    /// Whether, in the last step, a wall kept the body from moving as the wheels turned
    /// (the wheels slip).
    pub fn body_blocked(&self) -> bool {
        self.blocked
    }

    /// Shaft speed of each output port (A, B, C), degrees per second.
    pub fn shaft_speeds_deg_s(&self) -> [f64; 3] {
        self.shaft_deg_s
    }

    /// The body outline at the current pose, `[x_cm, y_cm]` points (for drawings).
    pub fn outline(&self) -> Vec<[f64; 2]> {
        self.outline_at(self.pose)
            .iter()
            .map(|p| [p.x, p.y])
            .collect()
    }

    /// The arena.
    pub fn arena(&self) -> &Arena {
        &self.arena
    }

    /// The robot config.
    pub fn robot(&self) -> &RobotConfig {
        &self.robot
    }
}

/// The smallest and largest coordinates of `pts`.
fn bounding_box(pts: &[Vec2]) -> (Vec2, Vec2) {
    let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in pts {
        lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    (lo, hi)
}

/// `fmath::exp(x)`, remembered for the few `x` a run uses (one per motor time constant at the
/// one sub-step length): the motors' lag is otherwise an `exp` per wheel per millisecond.
fn cached_exp(cache: &mut [(u64, f64); 3], x: f64) -> f64 {
    let bits = x.to_bits();
    if let Some(&(_, v)) = cache.iter().find(|(b, _)| *b == bits) {
        return v;
    }
    let v = fmath::exp(x);
    cache.rotate_right(1);
    cache[0] = (bits, v);
    v
}

/// `n` or `-n`, whichever points along `d`.
fn toward(n: Vec2, d: Vec2) -> Vec2 {
    if n.dot(d) >= 0.0 {
        n
    } else {
        n.scale(-1.0)
    }
}

/// A limit `a·x <= b` on a sub-step's motion x = (right wheel travel, left wheel travel,
/// scaled sideways skid).
type Limit = ([f64; 3], f64);

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The point nearest to `want` that satisfies every limit. In three dimensions at most three
/// limits are active at the answer, so it is `want` itself or its projection onto the
/// crossing of one, two or three limit planes — whichever allowed candidate is nearest.
/// `None` if no candidate is allowed (the limits contradict each other: wedged).
fn nearest_allowed(limits: &[Limit], want: [f64; 3]) -> Option<[f64; 3]> {
    if allows(limits, want) {
        return Some(want);
    }
    nearest_limited(limits, want)
}

/// Whether `x` keeps every limit (to 1e-9).
fn allows(limits: &[Limit], x: [f64; 3]) -> bool {
    limits.iter().all(|&(a, b)| dot3(a, x) <= b + 1e-9)
}

/// [`nearest_allowed`] when `want` itself breaks a limit.
#[inline(never)]
fn nearest_limited(limits: &[Limit], want: [f64; 3]) -> Option<[f64; 3]> {
    let ok = |x: [f64; 3]| allows(limits, x);
    let dist = |x: [f64; 3]| {
        let d = [x[0] - want[0], x[1] - want[1], x[2] - want[2]];
        dot3(d, d)
    };
    // The best candidate so far with its distance (what `dist` of it gives again). A
    // candidate no nearer cannot replace it, allowed or not, so the limits (a dot product
    // each) are checked only for nearer ones: the tests are pure, their order changes nothing.
    let mut best: Option<([f64; 3], f64)> = None;
    let mut consider = |x: Option<[f64; 3]>| {
        if let Some(x) = x {
            if x.iter().all(|v| v.is_finite()) {
                let d = dist(x);
                if best.is_none_or(|(_, b)| d < b) && ok(x) {
                    best = Some((x, d));
                }
            }
        }
    };
    consider(Some([0.0; 3]));
    let n = limits.len();
    if n > GRAM_MAX {
        for i in 0..n {
            consider(project(&[limits[i]], want));
            for j in i + 1..n {
                consider(project(&[limits[i], limits[j]], want));
                for k in j + 1..n {
                    consider(project(&[limits[i], limits[j], limits[k]], want));
                }
            }
        }
        return best.map(|(x, _)| x);
    }
    // The numbers each projection starts from, `dot3(a_i, a_j)` and `dot3(a_i, want) - b_i`,
    // worked out once per limit and pair rather than once per subset that holds them: the
    // same products summed in the same order (and each product, so `dot3`, is symmetric bit
    // for bit), so the projections are those `project` gives.
    let mut gram = Gram {
        dots: [[0.0; GRAM_MAX]; GRAM_MAX],
        rhs: [0.0; GRAM_MAX],
    };
    for i in 0..n {
        for j in i..n {
            let d = dot3(limits[i].0, limits[j].0);
            gram.dots[i][j] = d;
            gram.dots[j][i] = d;
        }
        gram.rhs[i] = dot3(limits[i].0, want) - limits[i].1;
    }
    for i in 0..n {
        consider(gram.project(limits, [i], want));
        for j in i + 1..n {
            consider(gram.project(limits, [i, j], want));
            for k in j + 1..n {
                consider(gram.project(limits, [i, j, k], want));
            }
        }
    }
    best.map(|(x, _)| x)
}

/// Most limits [`nearest_limited`] tabulates the products of; more (a body wedged among many
/// walls) are multiplied out subset by subset.
const GRAM_MAX: usize = 8;

/// The dot products of the limits' normals with each other and the right-hand sides
/// `dot3(a_i, want) - b_i`, for [`Gram::project`].
struct Gram {
    dots: [[f64; GRAM_MAX]; GRAM_MAX],
    rhs: [f64; GRAM_MAX],
}

impl Gram {
    /// [`project`] onto the limits with these indices, from the tabulated numbers.
    fn project<const M: usize>(
        &self,
        limits: &[Limit],
        idx: [usize; M],
        want: [f64; 3],
    ) -> Option<[f64; 3]> {
        let mut g = [[0.0; 4]; M];
        for (row, &i) in g.iter_mut().zip(&idx) {
            for (v, &j) in row.iter_mut().zip(&idx) {
                *v = self.dots[i][j];
            }
            row[3] = self.rhs[i];
        }
        solve(&idx.map(|i| limits[i]), want, g)
    }
}

/// `want` projected onto the crossing of the limits' planes `a·x = b` (one to three of
/// them): x = want − Σ λ_i a_i with the λ that put x on every plane. `None` if the planes
/// are (nearly) dependent.
///
/// The count is a constant so that each of the three sizes is compiled with its loops laid
/// out: the same operations in the same order, without the loop bookkeeping (this runs up to
/// 25 times in a sub-step pressed against a wall).
fn project<const M: usize>(planes: &[Limit; M], want: [f64; 3]) -> Option<[f64; 3]> {
    // Gram matrix G λ = A·want − b, solved by Gaussian elimination (m <= 3).
    let mut g = [[0.0; 4]; M];
    for (i, &(ai, bi)) in planes.iter().enumerate() {
        for (j, &(aj, _)) in planes.iter().enumerate() {
            g[i][j] = dot3(ai, aj);
        }
        g[i][3] = dot3(ai, want) - bi;
    }
    solve(planes, want, g)
}

/// [`project`] from its Gram matrix `g` (the planes' normals' dot products, then the
/// right-hand side in the last column). Inlined: laid out for its size, it is a few dozen
/// operations, and a call costs a good part of that.
#[inline(always)]
fn solve<const M: usize>(
    planes: &[Limit; M],
    want: [f64; 3],
    mut g: [[f64; 4]; M],
) -> Option<[f64; 3]> {
    let m = M;
    for col in 0..m {
        let pivot = (col..m).max_by(|&x, &y| g[x][col].abs().total_cmp(&g[y][col].abs()))?;
        if g[pivot][col].abs() < 1e-12 {
            return None;
        }
        g.swap(col, pivot);
        let pivot_row = g[col];
        for (row, r) in g.iter_mut().enumerate().take(m) {
            if row != col {
                let f = r[col] / pivot_row[col];
                for (v, p) in r.iter_mut().zip(pivot_row).skip(col) {
                    *v -= f * p;
                }
            }
        }
    }
    let mut x = want;
    for (i, &(a, _)) in planes.iter().enumerate() {
        let lambda = g[i][3] / g[i][i];
        for (v, a) in x.iter_mut().zip(a) {
            *v -= lambda * a;
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn an_allowed_motion_is_kept() {
        let limits = [([1.0, 0.0, 0.0], 1.0)];
        assert_eq!(
            nearest_allowed(&limits, [0.5, 2.0, 0.0]),
            Some([0.5, 2.0, 0.0])
        );
    }

    #[test]
    fn one_limit_projects_onto_its_plane() {
        // x + y <= 0 from (1, 1, 0): the nearest allowed point is the origin.
        let limits = [([1.0, 1.0, 0.0], 0.0)];
        let got = nearest_allowed(&limits, [1.0, 1.0, 0.0]).unwrap();
        assert!(close(got, [0.0, 0.0, 0.0]), "{got:?}");
        // x <= 0.25 from (1, 1, 1): only x changes.
        let limits = [([1.0, 0.0, 0.0], 0.25)];
        let got = nearest_allowed(&limits, [1.0, 1.0, 1.0]).unwrap();
        assert!(close(got, [0.25, 1.0, 1.0]), "{got:?}");
    }

    #[test]
    fn two_and_three_limits_meet_at_their_crossing() {
        let limits = [([1.0, 0.0, 0.0], 0.5), ([0.0, 1.0, 0.0], -0.5)];
        let got = nearest_allowed(&limits, [1.0, 1.0, 0.0]).unwrap();
        assert!(close(got, [0.5, -0.5, 0.0]), "{got:?}");
        let limits = [
            ([1.0, 0.0, 0.0], 0.0),
            ([0.0, 1.0, 0.0], 0.0),
            ([0.0, 0.0, 1.0], 0.0),
        ];
        let got = nearest_allowed(&limits, [1.0, 2.0, 3.0]).unwrap();
        assert!(close(got, [0.0, 0.0, 0.0]), "{got:?}");
    }

    #[test]
    fn contradicting_limits_are_wedged() {
        let limits = [([1.0, 0.0, 0.0], -1.0), ([-1.0, 0.0, 0.0], -1.0)];
        assert_eq!(nearest_allowed(&limits, [0.0, 0.0, 0.0]), None);
    }

    /// Scenario A's south wall (y = 0) along the robot's right side, touching the right end
    /// of the bar; then 250 ms of a spin at power 80, `toward` the wall or away from it.
    fn spin_beside_a_wall(toward: bool) -> World {
        let mut w = World::load("scenario-a", RobotConfig::default_thesis(), 1).unwrap();
        let half_bar = w.robot().geometry.bumper_width_cm / 2.0;
        w.set_pose(Pose::new(35.0, half_bar + 0.05, 0.0));
        assert_eq!(w.bumpers(), (false, true));
        let (right, left) = if toward { (-80, 80) } else { (80, -80) };
        let mut pwm = [0i8; 3];
        pwm[usize::from(w.robot().ports.right_wheel)] = right;
        pwm[usize::from(w.robot().ports.left_wheel)] = left;
        for _ in 0..250 {
            w.step(0.001, pwm, [true; 3], 8400);
        }
        assert!(!w.body_overlaps_wall());
        w
    }

    #[test]
    fn turning_into_a_side_wall_holds_the_bumper_and_turning_away_frees_it() {
        let held = spin_beside_a_wall(true);
        assert_eq!(held.bumpers(), (false, true), "{:?}", held.pose());
        let freed = spin_beside_a_wall(false);
        assert_eq!(freed.bumpers(), (false, false), "{:?}", freed.pose());
        // It turned away until its rear corner met the same wall (about 10°).
        assert!(freed.pose().heading_rad > 0.1, "{:?}", freed.pose());
    }

    /// A switch carried from an earlier pose (`carried`) reads as working the faces
    /// out afresh would: the robot pushed into walls and turned against them, millisecond
    /// by millisecond, each reading against a copy that forgot every carried switch.
    #[test]
    fn a_carried_switch_reads_as_a_fresh_one() {
        let mut w = World::load("scenario-a", RobotConfig::default_thesis(), 1).unwrap();
        w.set_pose(Pose::new(70.0 - 14.0 - 1.0, 35.0, 0.3));
        let (r, l) = (
            usize::from(w.robot().ports.right_wheel),
            usize::from(w.robot().ports.left_wheel),
        );
        let mut carried = (0, 0);
        for (right, left) in [(60, 60), (80, -20), (-10, 70), (50, 50), (70, -70)] {
            let mut pwm = [0i8; 3];
            pwm[r] = right;
            pwm[l] = left;
            for _ in 0..400 {
                w.step(0.001, pwm, [true; 3], 8400);
                let before = w.switches.get();
                let got = w.bumpers();
                let fresh = w.clone();
                fresh.switches.set([None; 2]);
                fresh.contacts.set(None);
                assert_eq!(got, fresh.bumpers(), "{:?}", w.pose());
                for (b, a) in before.iter().zip(w.switches.get()) {
                    match (b, a) {
                        (Some((_, Switch::Pressed(_))), Some(_)) if *b == a => carried.0 += 1,
                        (Some((_, Switch::Clear(_))), Some(_)) if *b == a => carried.1 += 1,
                        _ => {}
                    }
                }
            }
        }
        assert!(carried.0 > 0 && carried.1 > 0, "{carried:?}");
    }

    /// A box clearance carried from pose to pose (`box_still_clear`) moves the robot as
    /// finding the near walls afresh would: a world in step with one that forgets every
    /// carried clearance before each millisecond, driven along and into walls.
    #[test]
    fn a_carried_box_clearance_moves_the_robot_as_a_fresh_one() {
        let mut w = World::load("scenario-c", RobotConfig::default_thesis(), 1).unwrap();
        let start = w.pose();
        w.set_pose(Pose::new(start.x_cm, start.y_cm, start.heading_rad + 0.7));
        let mut fresh = w.clone();
        let (r, l) = (
            usize::from(w.robot().ports.right_wheel),
            usize::from(w.robot().ports.left_wheel),
        );
        let mut carried = 0;
        for (right, left) in [(50, 50), (60, 20), (50, -50), (70, 70), (-40, 60), (80, 75)] {
            let mut pwm = [0i8; 3];
            pwm[r] = right;
            pwm[l] = left;
            for _ in 0..1500 {
                let before = w.around.box_clear;
                w.step(0.001, pwm, [true; 3], 8400);
                fresh.around.box_clear = None;
                fresh.step(0.001, pwm, [true; 3], 8400);
                assert_eq!(
                    w.pose().to_array().map(f64::to_bits),
                    fresh.pose().to_array().map(f64::to_bits)
                );
                assert_eq!(w.around.near, fresh.around.near, "{:?}", w.pose());
                assert_eq!(w.around.shape, fresh.around.shape, "{:?}", w.pose());
                assert_eq!(w.bumpers(), fresh.bumpers(), "{:?}", w.pose());
                if before.is_some() && w.around.box_clear == before {
                    carried += 1;
                }
            }
        }
        assert!(carried > 100, "only {carried} carried");
    }

    #[test]
    fn a_spin_into_a_front_wall_backs_the_robot_off() {
        // Square against scenario A's east wall (x = 70), both bumpers touching.
        let mut w = World::load("scenario-a", RobotConfig::default_thesis(), 1).unwrap();
        w.set_pose(Pose::new(70.0 - 14.0 - 0.05, 35.0, 0.0));
        let start = w.pose();
        // A left spin (right wheel forward) drives the right bar corner into the wall.
        let mut pwm = [0i8; 3];
        pwm[usize::from(w.robot().ports.right_wheel)] = 80;
        pwm[usize::from(w.robot().ports.left_wheel)] = -80;
        for _ in 0..250 {
            w.step(0.001, pwm, [true; 3], 8400);
        }
        let end = w.pose();
        assert!(!w.body_overlaps_wall());
        assert!(end.heading_rad > 0.2, "it turned: {end:?}");
        assert!(end.x_cm < start.x_cm - 1.0, "it backed off: {end:?}");
        assert_eq!(
            w.bumpers(),
            (false, true),
            "the right corner slides along the wall"
        );
    }
}
