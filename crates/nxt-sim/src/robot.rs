//! The robot as configured in `configs/robot.toml`: which brick port each sensor and wheel uses,
//! the body and bumper geometry, the motor model and the sonar model.
//!
//! This module owns the description only. The 2D world ([`crate::world`]) turns it into
//! motion and sensor readings; the host-side brick API reads [`RobotConfig::ports`] to know
//! where to look. The defaults reproduce the thesis robot (Martínez-Tenor 2013, §3.1 and §5.1):
//! an NXT 9797 differential drive with 56 mm wheels 11 cm apart, a two-contact front bumper on
//! inputs 2 and 3, an ultrasonic sensor on input 4 mounted 13 cm behind the bumper front, the
//! right wheel on output B and the left on C.
//!
//! Port numbers are 0-based everywhere in code: input 1..=4 is 0..=3, output A, B, C is 0, 1, 2.
//!
//! Key type: [`RobotConfig`], loaded with [`RobotConfig::load`] or [`RobotConfig::default_thesis`].

use serde::{Deserialize, Deserializer, Serialize};

use nxt_common::configs::{self, ConfigKind, FindError, Located};

/// Everything the simulator and the brick API need to know about the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// A label shown in summaries.
    #[serde(default = "default_name")]
    pub name: String,
    /// Which brick port each sensor and wheel is plugged into (0-based).
    pub ports: Ports,
    /// Body, wheels, bumper and sonar placement.
    pub geometry: Geometry,
    /// How a wheel's speed follows the applied power.
    pub motor: MotorModel,
    /// How the ultrasonic sensor sees (and misses) walls.
    pub sonar: SonarModel,
    /// Raw A/D values the touch sensors produce.
    #[serde(default)]
    pub touch: TouchModel,
}

fn default_name() -> String {
    "robot".to_string()
}

/// Port assignment, 0-based: input 1..=4 → 0..=3, output A, B, C → 0, 1, 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawPorts")]
pub struct Ports {
    /// Input port of the right bumper contact (thesis: input 2 → 1).
    pub right_bumper: u8,
    /// Input port of the left bumper contact (thesis: input 3 → 2).
    pub left_bumper: u8,
    /// Input port of the ultrasonic sensor (thesis: input 4 → 3).
    pub sonar: u8,
    /// Output port of the right wheel motor (thesis: B → 1).
    pub right_wheel: u8,
    /// Output port of the left wheel motor (thesis: C → 2).
    pub left_wheel: u8,
}

/// The unchecked form of [`Ports`], so that a bad assignment is reported at its TOML position.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPorts {
    right_bumper: u8,
    left_bumper: u8,
    sonar: u8,
    right_wheel: u8,
    left_wheel: u8,
}

impl TryFrom<RawPorts> for Ports {
    type Error = String;

    fn try_from(r: RawPorts) -> Result<Self, Self::Error> {
        for (name, p) in [
            ("right_bumper", r.right_bumper),
            ("left_bumper", r.left_bumper),
            ("sonar", r.sonar),
        ] {
            if p > 3 {
                return Err(format!(
                    "ports.{name} = {p} is not an input port; use 0..=3 (input 1..4)"
                ));
            }
        }
        for (name, p) in [("right_wheel", r.right_wheel), ("left_wheel", r.left_wheel)] {
            if p > 2 {
                return Err(format!(
                    "ports.{name} = {p} is not an output port; use 0..=2 (A, B, C)"
                ));
            }
        }
        if r.right_bumper == r.left_bumper || r.right_bumper == r.sonar || r.left_bumper == r.sonar
        {
            return Err(format!(
                "input ports must differ: right_bumper {}, left_bumper {}, sonar {}",
                r.right_bumper, r.left_bumper, r.sonar
            ));
        }
        if r.right_wheel == r.left_wheel {
            return Err(format!(
                "right_wheel and left_wheel both use output {}; give each wheel its own port",
                r.right_wheel
            ));
        }
        Ok(Ports {
            right_bumper: r.right_bumper,
            left_bumper: r.left_bumper,
            sonar: r.sonar,
            right_wheel: r.right_wheel,
            left_wheel: r.left_wheel,
        })
    }
}

/// Body geometry in the robot frame: origin at the middle of the wheel axle, x forward, y left.
/// All lengths in centimetres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Wheel diameter (NXT 9797 wheel: 5.6 cm).
    #[serde(deserialize_with = "length_cm")]
    pub wheel_diameter_cm: f64,
    /// Distance between the two wheel contact points (thesis: 11 cm).
    #[serde(deserialize_with = "length_cm")]
    pub track_cm: f64,
    /// From the axle back to the rear edge of the body (caster end).
    #[serde(deserialize_with = "length_cm")]
    pub body_rear_cm: f64,
    /// Full width of the body including the wheels.
    #[serde(deserialize_with = "length_cm")]
    pub body_width_cm: f64,
    /// From the axle forward to the front face of the bumper.
    #[serde(deserialize_with = "length_cm")]
    pub bumper_front_cm: f64,
    /// Width of the bumper bar's front face. Narrower than the body, the corners between the
    /// bumper and the body sides are cut at 45°; wider (the thesis robot's bar sticks out past
    /// the wheels), the bar's ends overhang the sides by half the difference and a wall
    /// touching an end presses that side's switch, as a wall touching its half of the face does.
    pub bumper_width_cm: f64,
    /// Dead zone in the middle of the bumper face between the two contacts.
    #[serde(deserialize_with = "non_negative")]
    pub bumper_gap_cm: f64,
    /// Front-to-back depth of the bumper bar, i.e. the length of its overhanging ends (only
    /// used when the bar is wider than the body).
    #[serde(default = "default_bumper_depth", deserialize_with = "length_cm")]
    pub bumper_depth_cm: f64,
    /// How close a wall must be to a contact's face to press it.
    #[serde(deserialize_with = "length_cm")]
    pub press_tolerance_cm: f64,
    /// From the axle forward to the sonar's transducers (thesis: 13 cm behind the bumper front).
    pub sonar_forward_cm: f64,
    /// What skidding the body sideways costs against the wheels slipping along their
    /// rolling direction, per cm² (2: both tyres slide as easily sideways as along; large:
    /// the body only moves as its wheels roll). Default 20, calibrated against the thesis
    /// robot's recorded transitions (`scripts/calibration`).
    #[serde(default = "default_skid_cost", deserialize_with = "positive")]
    pub skid_cost: f64,
}

fn default_skid_cost() -> f64 {
    20.0
}

fn default_bumper_depth() -> f64 {
    2.0
}

/// First-order motor model of one NXT servo driving a wheel directly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorModel {
    /// Shaft speed at power 100 on a battery at `nominal_battery_mv` (thesis: "above 700
    /// degrees" in 1 s from rest, i.e. about 730°/s with the spin-up).
    #[serde(deserialize_with = "speed_deg_s")]
    pub max_speed_deg_s: f64,
    /// The battery voltage at which `max_speed_deg_s` holds; speed scales with voltage / this.
    #[serde(deserialize_with = "battery_mv")]
    pub nominal_battery_mv: f64,
    /// Time constant of speeding up (and of slowing down while power is applied).
    #[serde(deserialize_with = "seconds")]
    pub time_constant_s: f64,
    /// Time constant of slowing down when the off phase brakes (fast stop).
    #[serde(deserialize_with = "seconds")]
    pub brake_time_constant_s: f64,
    /// Time constant of slowing down when the off phase floats (slow coast-down).
    #[serde(deserialize_with = "seconds")]
    pub float_time_constant_s: f64,
    /// Fraction by which the right wheel is slower than the left at the nominal battery, so
    /// that "forward" curves to the right (thesis §5.2). It grows as the battery runs down.
    #[serde(deserialize_with = "fraction")]
    pub drift_bias: f64,
    /// Wheel speed factor while the body is pushed against a wall and the wheels slip.
    #[serde(deserialize_with = "fraction")]
    pub blocked_speed_factor: f64,
}

/// The ultrasonic sensor as seen in the thesis (§5.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SonarModel {
    /// Half the opening angle of the sound cone (default 12.5°, a 25° cone).
    #[serde(deserialize_with = "non_negative")]
    pub half_angle_deg: f64,
    /// How many rays sample the cone (at least 1; 1 is a single ray along the axis).
    #[serde(deserialize_with = "at_least_one")]
    pub rays: u32,
    /// Farthest distance ever measured (thesis: about 147 cm); beyond it the answer is 255.
    #[serde(deserialize_with = "sonar_cm")]
    pub max_range_cm: f64,
    /// Beyond this distance echoes are often lost (thesis: frequently above 142 cm).
    #[serde(deserialize_with = "sonar_cm")]
    pub unreliable_from_cm: f64,
    /// Probability of losing an echo beyond `unreliable_from_cm`.
    #[serde(deserialize_with = "fraction")]
    pub unreliable_dropout_probability: f64,
    /// Smallest angle between the sonar axis and a wall that still returns an echo
    /// (thesis: about 42°); a more grazing wall reflects the sound away.
    #[serde(deserialize_with = "non_negative")]
    pub min_incidence_deg: f64,
    /// Uniform measurement noise, ± this many centimetres.
    #[serde(deserialize_with = "non_negative")]
    pub noise_cm: f64,
    /// Probability that any measurement is lost (255).
    #[serde(deserialize_with = "fraction")]
    pub dropout_probability: f64,
}

/// Raw A/D readings of a touch sensor (protocol reference Part I §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TouchModel {
    /// Raw value while pressed (about 183; the firmware says "pressed" at ≤ 460).
    pub pressed_raw: u16,
    /// Raw value while released (1023).
    pub released_raw: u16,
}

impl Default for TouchModel {
    fn default() -> Self {
        TouchModel {
            pressed_raw: 183,
            released_raw: 1023,
        }
    }
}

/// Why a robot config could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The name or path did not lead to a file.
    #[error(transparent)]
    Find(#[from] FindError),
    /// The file is not valid TOML or a value is out of range.
    #[error(transparent)]
    At(Located),
}

/// The embedded thesis robot; it is checked by a unit test, so parsing it cannot fail at run time.
const THESIS_TOML: &str = include_str!("../../../configs/robot.toml");

impl RobotConfig {
    /// The robot every run uses: `configs/robot.toml` (or the embedded copy). The one place
    /// that names it.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load("robot")
    }

    /// Load a robot by name (`robot` → `./configs/robot.toml`, then the embedded copy) or path.
    pub fn load(name_or_path: &str) -> Result<Self, ConfigError> {
        let src = configs::find(ConfigKind::Top, name_or_path)?;
        Self::from_toml(&src.text, &src.origin)
    }

    /// Parse and check a robot config; `origin` names the file in error messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: RobotConfig = toml::from_str(text).map_err(|e| {
            ConfigError::At(Located::at(
                text,
                origin,
                e.span().map_or(0, |s| s.start),
                e.message(),
            ))
        })?;
        cfg.check().map_err(|(key, message)| {
            let (line, column) = key_position(text, key);
            ConfigError::At(Located {
                origin: origin.to_string(),
                line,
                column,
                message,
            })
        })?;
        Ok(cfg)
    }

    /// The thesis robot, i.e. the embedded `configs/robot.toml`.
    pub fn default_thesis() -> Self {
        match Self::from_toml(THESIS_TOML, "<embedded>/configs/robot.toml") {
            Ok(cfg) => cfg,
            // Only reachable if the shipped file is broken, which `embedded_robot_parses` catches.
            Err(e) => panic!("embedded robot.toml is invalid: {e}"),
        }
    }

    /// Checks that relate several fields; an error names the key it is reported at.
    fn check(&self) -> Result<(), (&'static str, String)> {
        let g = &self.geometry;
        if g.bumper_width_cm > 2.0 * g.body_width_cm {
            return Err((
                "bumper_width_cm",
                format!(
                    "geometry.bumper_width_cm {} is more than twice body_width_cm {}; a bar that wide would not stay on the robot",
                    g.bumper_width_cm, g.body_width_cm
                ),
            ));
        }
        if g.bumper_width_cm > g.body_width_cm
            && g.bumper_depth_cm >= g.bumper_front_cm + g.body_rear_cm
        {
            return Err((
                "bumper_depth_cm",
                format!(
                    "geometry.bumper_depth_cm {} is deeper than the body is long ({} cm)",
                    g.bumper_depth_cm,
                    g.bumper_front_cm + g.body_rear_cm
                ),
            ));
        }
        if g.bumper_gap_cm >= g.bumper_width_cm {
            return Err((
                "bumper_gap_cm",
                format!(
                    "geometry.bumper_gap_cm {} leaves no contact on a {} cm bumper",
                    g.bumper_gap_cm, g.bumper_width_cm
                ),
            ));
        }
        let chamfer = (g.body_width_cm - g.bumper_width_cm) / 2.0;
        if chamfer >= g.bumper_front_cm + g.body_rear_cm {
            return Err((
                "bumper_width_cm",
                format!(
                    "geometry: the bumper corners ({chamfer} cm) do not fit on a body {} cm long",
                    g.bumper_front_cm + g.body_rear_cm
                ),
            ));
        }
        if !g.sonar_forward_cm.is_finite()
            || g.sonar_forward_cm > g.bumper_front_cm
            || g.sonar_forward_cm < -g.body_rear_cm
        {
            return Err((
                "sonar_forward_cm",
                format!(
                    "geometry.sonar_forward_cm {} puts the sonar outside the body ({} .. {} cm)",
                    g.sonar_forward_cm, -g.body_rear_cm, g.bumper_front_cm
                ),
            ));
        }
        let s = &self.sonar;
        if s.unreliable_from_cm > s.max_range_cm {
            return Err((
                "unreliable_from_cm",
                format!(
                    "sonar.unreliable_from_cm {} is beyond max_range_cm {}",
                    s.unreliable_from_cm, s.max_range_cm
                ),
            ));
        }
        if s.half_angle_deg >= 90.0 {
            return Err((
                "half_angle_deg",
                format!("sonar.half_angle_deg {} must be below 90", s.half_angle_deg),
            ));
        }
        if s.min_incidence_deg > 90.0 {
            return Err((
                "min_incidence_deg",
                format!(
                    "sonar.min_incidence_deg {} must be at most 90",
                    s.min_incidence_deg
                ),
            ));
        }
        // The A/D is 10 bits, and the firmware says "pressed" at raw ≤ 460 (FW c_input.c, see
        // `sim::firmware::input::PRESSED_THRESHOLD`): a model outside that would never (or
        // always) press the bumper.
        let t = &self.touch;
        let limit = crate::firmware::input::PRESSED_THRESHOLD;
        if t.pressed_raw > limit {
            return Err((
                "pressed_raw",
                format!(
                    "touch.pressed_raw {} must be 0 … {limit} (the firmware reads \"pressed\" at raw ≤ {limit}; the A/D gives 0 … 1023)",
                    t.pressed_raw
                ),
            ));
        }
        if t.released_raw <= limit || t.released_raw > 1023 {
            return Err((
                "released_raw",
                format!(
                    "touch.released_raw {} must be {} … 1023 (above the firmware's \"pressed\" threshold {limit}, and above pressed_raw {})",
                    t.released_raw,
                    limit + 1,
                    t.pressed_raw
                ),
            ));
        }
        Ok(())
    }
}

/// 1-based (line, column) of the first line that assigns `key`, or (1, 1).
fn key_position(text: &str, key: &str) -> (usize, usize) {
    text.lines()
        .enumerate()
        .find_map(|(i, line)| {
            let rest = line.trim_start().strip_prefix(key)?;
            rest.trim_start()
                .starts_with('=')
                .then(|| (i + 1, line.len() - line.trim_start().len() + 1))
        })
        .unwrap_or((1, 1))
}

fn finite<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    let v = f64::deserialize(d)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!(
            "{v} is not a finite number"
        )))
    }
}

/// A finite number that passes `ok`, or the error "`v` `why`".
fn checked<'de, D: Deserializer<'de>>(
    d: D,
    ok: impl Fn(f64) -> bool,
    why: &str,
) -> Result<f64, D::Error> {
    let v = finite(d)?;
    if ok(v) {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!("{v} {why}")))
    }
}

fn positive<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    checked(d, |v| v > 0.0, "must be greater than 0")
}

/// A value greater than 0 and at most `$max`: what a robot can physically be, so a typo of
/// a few zeros is named rather than simulated.
macro_rules! up_to {
    ($name:ident, $max:expr, $unit:expr) => {
        fn $name<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            let v = finite(d)?;
            if v <= 0.0 {
                Err(serde::de::Error::custom(format!(
                    "{v} must be greater than 0"
                )))
            } else if v > $max {
                Err(serde::de::Error::custom(format!(
                    "{v} is out of range: at most {} {}",
                    $max, $unit
                )))
            } else {
                Ok(v)
            }
        }
    };
}

// An NXT motor turns about 1000°/s unloaded at most; a robot of a metre is no NXT robot.
up_to!(speed_deg_s, 5000.0, "°/s");
up_to!(battery_mv, 20000.0, "mV");
up_to!(seconds, 60.0, "s");
up_to!(length_cm, 1000.0, "cm");
// The sonar answers in whole centimetres up to 254 (255 is "no echo").
up_to!(sonar_cm, 254.0, "cm");

fn non_negative<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    checked(d, |v| v >= 0.0, "must not be negative")
}

fn fraction<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    checked(d, |v| (0.0..=1.0).contains(&v), "must be between 0 and 1")
}

fn at_least_one<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let v = u32::deserialize(d)?;
    if (1..=64).contains(&v) {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!("{v} rays: use 1..=64")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `THESIS_TOML` with `from` (which must be in it) replaced once by `to`, and the error it
    /// gives when read as `file`.
    fn refused(from: &str, to: &str, file: &str) -> (String, String) {
        assert!(THESIS_TOML.contains(from), "{from}");
        let text = THESIS_TOML.replacen(from, to, 1);
        let e = RobotConfig::from_toml(&text, file).unwrap_err().to_string();
        (text, e)
    }

    /// The 1-based number of the first line of `text` that starts with `prefix`.
    fn line_of(text: &str, prefix: &str) -> usize {
        text.lines().position(|l| l.starts_with(prefix)).unwrap() + 1
    }

    #[test]
    fn physically_impossible_motor_geometry_and_sonar_values_are_refused() {
        for (from, to, max) in [
            (
                "max_speed_deg_s = 730.0",
                "max_speed_deg_s = 1e12",
                "at most 5000 °/s",
            ),
            (
                "nominal_battery_mv = 8400.0",
                "nominal_battery_mv = 1e9",
                "at most 20000 mV",
            ),
            (
                "time_constant_s = 0.04",
                "time_constant_s = 1e6",
                "at most 60 s",
            ),
            ("track_cm = 11.0", "track_cm = 1e7", "at most 1000 cm"),
            (
                "max_range_cm = 147.0",
                "max_range_cm = 1e5",
                "at most 254 cm",
            ),
        ] {
            let (text, e) = refused(from, to, "robot.toml");
            let line = line_of(&text, to);
            assert!(e.starts_with(&format!("robot.toml:{line}:")), "{to}: {e}");
            assert!(e.contains(&format!("is out of range: {max}")), "{to}: {e}");
        }
    }

    /// Touch readings the firmware cannot produce or tell apart are refused.
    #[test]
    fn touch_raw_values_outside_the_firmware_range_are_refused() {
        for (from, to, key) in [
            ("pressed_raw = 183", "pressed_raw = 2000", "pressed_raw"),
            ("pressed_raw = 183", "pressed_raw = 500", "pressed_raw"),
            ("released_raw = 1023", "released_raw = 183", "released_raw"),
            ("released_raw = 1023", "released_raw = 1024", "released_raw"),
        ] {
            let (_, e) = refused(from, to, "robot.toml");
            assert!(e.contains(&format!("touch.{key}")), "{to}: {e}");
            assert!(e.starts_with("robot.toml:"), "{e}");
        }
    }

    #[test]
    fn embedded_robot_parses() {
        let r = RobotConfig::from_toml(THESIS_TOML, "robot.toml").unwrap();
        assert_eq!(r.ports.right_bumper, 1);
        assert_eq!(r.ports.left_bumper, 2);
        assert_eq!(r.ports.sonar, 3);
        assert_eq!(r.ports.right_wheel, 1);
        assert_eq!(r.ports.left_wheel, 2);
        assert!((r.geometry.bumper_front_cm - r.geometry.sonar_forward_cm - 13.0).abs() < 1e-9);
        assert_eq!(r, RobotConfig::default_thesis());
    }

    /// Each bad edit is refused with the reason; where the error knows the key's place, it
    /// names the key's line (and column, where `col` is given).
    #[test]
    fn bad_edits_are_refused_at_their_key_with_the_reason() {
        for (from, to, at, why) in [
            (
                "track_cm = 11.0",
                "track_cm = -3.0",
                Some(""),
                "greater than 0",
            ),
            (
                "left_bumper = 2",
                "left_bumper = 1",
                None,
                "input ports must differ",
            ),
            (
                "bumper_width_cm = 17.0",
                "bumper_width_cm = 40.0",
                Some("1: "),
                "more than twice body_width_cm",
            ),
            ("[motor]", "[motor]\nturbo = true", None, "turbo"),
        ] {
            let (text, err) = refused(from, to, "r.toml");
            let want = match at {
                Some(col) => {
                    let key = to.split(" =").next().unwrap_or(to);
                    format!("r.toml:{}:{col}", line_of(&text, key))
                }
                None => "r.toml:".to_string(),
            };
            assert!(err.starts_with(&want), "{to}: want {want:?}, got {err}");
            assert!(err.contains(why), "{to}: want {why:?}, got {err}");
        }
    }
}
