//! The 2D world of the virtual brick: an [`Arena`] of walls and obstacles, the robot's body on
//! two driven wheels, its two bumper contacts and its ultrasonic sensor.
//!
//! The firmware emulation ([`crate::sim::firmware`]) owns time and the brick's registers; it
//! calls [`World::step`] once per simulated millisecond with the applied PWM of each output and
//! reads sensors through [`World::analog_raw`] and [`World::sonar_ping`]. This module does no
//! I/O beyond loading TOML and reads no clock: time is the `dt_s` argument, randomness comes
//! from the seed given to [`World::new`], so a world is deterministic.
//!
//! Physics, kept simple and robust:
//! * each wheel's shaft speed follows the applied power with a first-order lag
//!   ([`crate::robot::MotorModel`]); braking stops it fast, floating lets it coast;
//! * the body moves by differential-drive kinematics and never overlaps a wall. Contacts
//!   have friction: pushed flat into a wall the body stops while the wheels keep turning (they
//!   slip — the reason the thesis penalises bumper contacts); a corner that hits first swings
//!   the body square against the wall; driving at a shallow angle slides it along the wall;
//!   a turn whose leading corner sweeps into a wall the robot faces rolls the robot back
//!   (its wheels roll, motors back-driven), while one that would have to shove it sideways
//!   holds the contact and pivots slowly or stalls (see `World::resolve`). This is what makes
//!   turning away from a pressed bumper free it more often than turning toward it, as the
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

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use arena::{Arena, Shape, WorldError};
use geom::{
    point_in_polygon, polygon_segment_overlap, ray_hit, segment_distance, Overlap, Segment, Vec2,
};

use crate::robot::RobotConfig;

/// Longest physics sub-step; a longer `dt_s` is split so walls cannot be tunnelled through.
const MAX_SUBSTEP_S: f64 = 0.002;
/// Longest `dt_s` honoured in one call (bounds the work a single call can do).
const MAX_STEP_S: f64 = 10.0;
/// A body corner this close to a wall is in contact with it (pivot point), cm.
const CONTACT_CM: f64 = 0.05;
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
    let r = a.rem_euclid(tau);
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
    /// Each switch's contact faces: its half of the bar's front face and, for a bar wider than
    /// the body, the bar's end on that side (a wall touching either pushes that switch).
    left_contact: [(Vec2, Vec2); 2],
    right_contact: [(Vec2, Vec2); 2],
    sonar: Vec2,
    /// Ground contacts of the right and left wheel.
    wheels: [Vec2; 2],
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
        let gap = (g.bumper_gap_cm / 2.0).min(hb);
        // A narrow bumper's cut corners are body, not bumper: its "end" is the face corner.
        let end_x = if hb <= hw { front } else { side_x };
        Body {
            outline,
            reach,
            left_contact: [
                (Vec2::new(front, gap), Vec2::new(front, hb)),
                (Vec2::new(front, hb), Vec2::new(end_x, hb)),
            ],
            right_contact: [
                (Vec2::new(front, -hb), Vec2::new(front, -gap)),
                (Vec2::new(end_x, -hb), Vec2::new(front, -hb)),
            ],
            sonar: Vec2::new(g.sonar_forward_cm, 0.0),
            wheels: [
                Vec2::new(0.0, -g.track_cm / 2.0),
                Vec2::new(0.0, g.track_cm / 2.0),
            ],
        }
    }
}

/// A robot in an arena: the physics and sensors the virtual brick drives.
///
/// Methods come in three families:
/// * input: [`World::step`] (advance time with the motors' PWM), [`World::set_pose`],
///   [`World::reset`];
/// * sensors, as the firmware reads them: [`World::analog_raw`], [`World::sonar_ping`]
///   (draws from the seeded noise stream);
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
    left_pressed: bool,
    right_pressed: bool,
    blocked: bool,
    rng: ChaCha8Rng,
}

impl World {
    /// A world with the robot at the arena's start pose, motors at rest.
    pub fn new(arena: Arena, robot: RobotConfig, seed: u64) -> World {
        let body = Body::new(&robot);
        let segments = arena.segments();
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
            left_pressed: false,
            right_pressed: false,
            blocked: false,
            rng: ChaCha8Rng::seed_from_u64(seed),
        };
        w.update_contacts();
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
        let g = &self.robot.geometry;
        let deg_to_cm = std::f64::consts::PI / 180.0 * g.wheel_diameter_cm / 2.0;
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
        let ds = (right + left) / 2.0;
        let dth = (right - left) / g.track_cm;
        let mid = self.pose.heading_rad + dth / 2.0;
        let wanted = Pose::new(
            self.pose.x_cm + ds * mid.cos(),
            self.pose.y_cm + ds * mid.sin(),
            self.pose.heading_rad + dth,
        );
        let (got, collided) = self.resolve(wanted);
        let asked = ds.abs() + dth.abs() * self.body.reach;
        let missed = got.position().minus(wanted.position()).len()
            + wrap_angle(got.heading_rad - wanted.heading_rad).abs() * self.body.reach;
        self.blocked = collided && asked > 1e-12 && missed > 0.25 * asked;
        self.pose = got;
        self.update_contacts();
        turned
    }

    /// Update each wheel motor's speed and return its rotation over `h` seconds.
    fn spin_motors(&mut self, h: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16) -> [f64; 3] {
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
        let mut turned = [0.0; 3];
        for (port, gain) in [(p.right_wheel, 1.0 - drift), (p.left_wheel, 1.0)] {
            let i = usize::from(port);
            let (Some(w), Some(&power), Some(&brakes)) =
                (self.shaft_deg_s.get_mut(i), pwm.get(i), brake.get(i))
            else {
                continue;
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
            let next = target + (*w - target) * (-h / tau.max(1e-6)).exp();
            let next = if next.is_finite() { next } else { 0.0 };
            turned[i] = (*w + next) / 2.0 * h;
            *w = next;
        }
        turned
    }

    /// Move the body to `wanted` or as near as walls allow; `true` if a wall was in the way.
    ///
    /// Contacts have Coulomb friction (`geometry.wall_friction`). Of the moves that respect it,
    /// the one that makes the wheels slip least wins:
    /// * back off: if the contact slides (below) and the wall pushes within
    ///   `geometry.back_off_max_deg` of the heading, roll the body back along its heading until
    ///   it clears — preferred over the rest, as rolling wheels do not skid;
    /// * slide: push the body straight back out of the wall, keeping the motion along it —
    ///   only if the contact point moves along the wall more than friction holds it;
    /// * pivot: turn the body about the contact point as the wheels drive (a corner that hits
    ///   first swings the body square against the wall, as the real bumper does) — only if
    ///   that touches nothing else;
    /// * stay where it is (pushed flat against a wall, the wheels just slip).
    fn resolve(&self, wanted: Pose) -> (Pose, bool) {
        let Some(hit) = self.deepest_overlap(wanted) else {
            return if self.inside(wanted) {
                (wanted, false)
            } else {
                (self.pose, true)
            };
        };
        let stuck_in_wall = self.overlaps(self.pose);
        let pivot_at = self.contact_near(hit.point).unwrap_or(hit.point);
        let sliding = self.slides(wanted, pivot_at, hit.push);
        let slid = if stuck_in_wall || sliding {
            self.push_out(wanted)
        } else {
            None
        };
        let pivoted =
            Some(self.pivot(wanted, pivot_at)).filter(|p| self.inside(*p) && !self.overlaps(*p));
        let stay = (!stuck_in_wall).then_some(self.pose);
        // A sliding contact that the robot can roll back from gives way that way: its wheels
        // roll (motors back-driven) rather than skid.
        let backed = if sliding && !stuck_in_wall {
            self.back_off(wanted)
        } else {
            None
        };
        let best = backed.or_else(|| {
            [slid, pivoted, stay]
                .into_iter()
                .flatten()
                .min_by(|a, b| self.slip(*a, wanted).total_cmp(&self.slip(*b, wanted)))
        });
        match best {
            Some(p) => (p, true),
            // Set into a wall by `set_pose` and wedged: take the move as is rather than freeze.
            None if self.inside(wanted) => (wanted, true),
            None => (self.pose, true),
        }
    }

    /// Whether the body point at `contact` (current pose) would slide along the wall when the
    /// body moves to `wanted`: its motion along the wall beats friction times its push into it.
    fn slides(&self, wanted: Pose, contact: Vec2, push: Vec2) -> bool {
        let n = push.len();
        if n < 1e-12 {
            return true;
        }
        let normal = push.scale(1.0 / n);
        let local = self.to_local(self.pose, contact);
        let moved = self.to_world(wanted, local).minus(contact);
        let into = -moved.dot(normal);
        let along = moved.minus(normal.scale(moved.dot(normal))).len();
        along > self.robot.geometry.wall_friction * into.max(0.0)
    }

    /// The corner of the body (current pose) touching a wall nearest to `point`, if any.
    fn contact_near(&self, point: Vec2) -> Option<Vec2> {
        self.outline_at(self.pose)
            .into_iter()
            .filter(|v| self.near(self.pose).any(|s| s.distance(*v) <= CONTACT_CM))
            .min_by(|a, b| a.minus(point).len().total_cmp(&b.minus(point).len()))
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

    /// `pose` rolled back (or forward) along its heading until it clears the walls — what a
    /// sliding contact does to a robot whose wheels roll but do not skid sideways — if every
    /// wall on the way pushes within `geometry.back_off_max_deg` of the heading.
    fn back_off(&self, mut pose: Pose) -> Option<Pose> {
        let min_cos = self.robot.geometry.back_off_max_deg.to_radians().cos();
        if self.robot.geometry.back_off_max_deg <= 0.0 {
            return None;
        }
        let (s, c) = pose.heading_rad.sin_cos();
        let ahead = Vec2::new(c, s);
        for _ in 0..RESOLVE_PASSES {
            let Some(hit) = self.deepest_overlap(pose) else {
                return self.inside(pose).then_some(pose);
            };
            let depth = hit.push.len();
            let along = hit.push.dot(ahead);
            if depth < 1e-12 || along.abs() < min_cos * depth {
                return None;
            }
            // Rolling by `t` along the heading moves the body `t * along / depth` out.
            let t = depth * depth / along;
            pose.x_cm += ahead.x * t * 1.001;
            pose.y_cm += ahead.y * t * 1.001;
        }
        None
    }

    /// The deepest overlap of the body at `pose` with any wall.
    fn deepest_overlap(&self, pose: Pose) -> Option<Overlap> {
        let poly = self.outline_at(pose);
        self.near(pose)
            .filter_map(|seg| polygon_segment_overlap(&poly, seg))
            .max_by(|a, b| a.push.len().total_cmp(&b.push.len()))
    }

    /// The current pose turned about `contact` by the rotation that best matches how the
    /// wheels want to move from the current pose to `wanted` (least squares over both wheels).
    fn pivot(&self, wanted: Pose, contact: Vec2) -> Pose {
        let mut num = 0.0;
        let mut den = 0.0;
        for wheel in self.body.wheels {
            let from = self.to_world(self.pose, wheel);
            let moved = self.to_world(wanted, wheel).minus(from);
            // Turning by `turn` about the contact moves this wheel by `turn * swing`.
            let swing = from.minus(contact).perp();
            num += swing.dot(moved);
            den += swing.dot(swing);
        }
        if den < 1e-12 {
            return self.pose;
        }
        let turn = num / den;
        let (s, c) = turn.sin_cos();
        let centre = contact.plus(self.pose.position().minus(contact).rotate(c, s));
        Pose::new(centre.x, centre.y, self.pose.heading_rad + turn)
    }

    /// How far the wheels' ground contacts at `got` are from where they wanted to be (cm²).
    fn slip(&self, got: Pose, wanted: Pose) -> f64 {
        self.body
            .wheels
            .iter()
            .map(|&w| {
                let d = self.to_world(got, w).minus(self.to_world(wanted, w));
                d.dot(d)
            })
            .sum()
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

    fn to_world(&self, pose: Pose, local: Vec2) -> Vec2 {
        let (s, c) = pose.heading_rad.sin_cos();
        pose.position().plus(local.rotate(c, s))
    }

    fn to_local(&self, pose: Pose, world: Vec2) -> Vec2 {
        let (s, c) = pose.heading_rad.sin_cos();
        world.minus(pose.position()).rotate(c, -s)
    }

    fn outline_at(&self, pose: Pose) -> [Vec2; 6] {
        let (s, c) = pose.heading_rad.sin_cos();
        let at = pose.position();
        self.body.outline.map(|p| at.plus(p.rotate(c, s)))
    }

    fn update_contacts(&mut self) {
        let tol = self.robot.geometry.press_tolerance_cm;
        let pressed = |faces: [(Vec2, Vec2); 2]| {
            faces.into_iter().any(|(a, b)| {
                let a = self.to_world(self.pose, a);
                let b = self.to_world(self.pose, b);
                match Segment::new(a, b) {
                    Some(face) => self
                        .near(self.pose)
                        .any(|s| segment_distance(&face, s) <= tol),
                    None => self.near(self.pose).any(|s| s.distance(a) <= tol),
                }
            })
        };
        let (left, right) = (
            pressed(self.body.left_contact),
            pressed(self.body.right_contact),
        );
        self.left_pressed = left;
        self.right_pressed = right;
    }

    /// Raw A/D reading 0..=1023 of input port p: touch sensors about 183 pressed and 1023
    /// released; 1023 when nothing analog is attached (including the sonar's port).
    pub fn analog_raw(&self, port: u8) -> u16 {
        let p = self.robot.ports;
        let t = self.robot.touch;
        let pressed = if port == p.left_bumper {
            self.left_pressed
        } else if port == p.right_bumper {
            self.right_pressed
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
        if port != self.robot.ports.sonar {
            return None;
        }
        let s = &self.robot.sonar;
        // Always draw the same three numbers so the stream does not depend on the geometry.
        let lost: f64 = self.rng.gen();
        let far_lost: f64 = self.rng.gen();
        let noise: f64 = self.rng.gen_range(-1.0..=1.0);
        let Some(d) = self.sonar_true_cm() else {
            return Some(255);
        };
        if lost < s.dropout_probability
            || (d > s.unreliable_from_cm && far_lost < s.unreliable_dropout_probability)
        {
            return Some(255);
        }
        let v = (d + noise * s.noise_cm).round().clamp(0.0, 254.0);
        // In 0..=254 after the clamp, so the cast is exact.
        Some(v as u8)
    }

    /// The noise-free distance the sonar would report: the nearest wall in its cone that
    /// faces it steeply enough and is within range, in cm from the transducers; `None` if
    /// no echo would come back.
    pub fn sonar_true_cm(&self) -> Option<f64> {
        let s = &self.robot.sonar;
        let origin = self.to_world(self.pose, self.body.sonar);
        let axis_angle = self.pose.heading_rad;
        let axis = Vec2::new(axis_angle.cos(), axis_angle.sin());
        let min_dot = s.min_incidence_deg.to_radians().sin();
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
            let dir = Vec2::new(a.cos(), a.sin());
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
        self.update_contacts();
    }

    /// Back to the arena's start pose with the motors at rest.
    pub fn reset(&mut self) {
        self.shaft_deg_s = [0.0; 3];
        self.set_pose(self.arena.start);
    }

    /// Whether the (left, right) bumper contacts are pressed.
    pub fn bumpers(&self) -> (bool, bool) {
        (self.left_pressed, self.right_pressed)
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
