//! The robot's health during a run, as the step machine sees it: the battery read every
//! [`HealthSettings::battery_every`] of run time, and the wheels' tacho deltas after every step.
//! Pure bookkeeping (readings and times in, verdicts out); the machine schedules the reads and
//! stops the run on a verdict. Key type: [`Health`].
//!
//! # The rules
//! * **Low battery**: a reading under [`HealthSettings::battery_low_mv`] (the doctor's
//!   threshold) warns when the battery falls under it, once per fall (a reading back above it
//!   re-arms the warning), so a long run on a tired battery warns once, not every minute.
//! * **Battery floor**: under [`HealthSettings::battery_floor_mv`] the run stops. Readings
//!   taken while driving sag under the motors' load (about 0.1 V on the virtual brick at
//!   power 80, more on a worn battery), so two readings in a row must be under the floor; the
//!   reading at set-up is taken with the motors still, so one is enough there.
//! * **Stuck**: a step in which some wheel was given power but every powered wheel turned
//!   less than [`STUCK_MAX_DEG`] is a stalled step; [`HealthSettings::stuck_steps`] stalled
//!   steps in a row stop the run. A step with both powers 0 (the "stop" action) neither
//!   counts nor breaks the series: it says nothing about the wheels. A wheel that slips
//!   against a wall still turns its tacho, so a robot pushing into a wall is not stuck here
//!   (the bumpers and the reward deal with that); a jammed gear train, a wedged robot whose
//!   wheels are held, a dead battery or an unplugged motor are. A fresh observation (after a
//!   pause or a reconnection) starts the series again: the robot may have been moved.

use std::time::Duration;

use crate::run::types::{ExitReason, HealthSettings, HealthSummary};

/// A powered wheel that turned less than this many degrees in a step did not move. A free
/// wheel turns 30° or more per 250 ms step at power 20 even on a battery at the floor; a held
/// one jitters by a degree or two on a real encoder.
pub const STUCK_MAX_DEG: i32 = 5;

/// What one battery reading means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatteryNote {
    /// The reading, mV.
    pub mv: u16,
    /// Under the low-battery threshold.
    pub low: bool,
    /// The first low reading after good ones: worth a warning now.
    pub warn: bool,
    /// Under the floor (one of the readings a stop needs).
    pub under_floor: bool,
    /// The run must stop (under the floor, see the module doc).
    pub stop: bool,
}

/// The battery and wheel bookkeeping of one run segment (see the module doc).
#[derive(Debug, Clone)]
pub struct Health {
    set: HealthSettings,
    first: Option<u16>,
    last: Option<u16>,
    min: Option<u16>,
    reads: u32,
    last_read_at: Duration,
    /// How long the last periodic read took (`None` before the first).
    read_time: Option<Duration>,
    low: bool,
    low_warnings: u32,
    under_floor: u32,
    stalled: u32,
    stalled_from: u64,
    stuck_events: u32,
    stop: Option<ExitReason>,
}

impl Health {
    /// Nothing read yet.
    pub fn new(set: HealthSettings) -> Self {
        Self {
            set,
            first: None,
            last: None,
            min: None,
            reads: 0,
            last_read_at: Duration::ZERO,
            read_time: None,
            low: false,
            low_warnings: 0,
            under_floor: 0,
            stalled: 0,
            stalled_from: 0,
            stuck_events: 0,
            stop: None,
        }
    }

    /// The settings in force.
    pub fn settings(&self) -> &HealthSettings {
        &self.set
    }

    /// The reading at set-up, taken at `now` with the motors still (`None`: it failed).
    pub fn at_setup(&mut self, now: Duration, mv: Option<u16>) -> Option<BatteryNote> {
        self.last_read_at = now;
        let mv = mv?;
        self.first = Some(mv);
        Some(self.note(mv, true))
    }

    /// True when a periodic reading is due at `now`.
    pub fn battery_due(&self, now: Duration) -> bool {
        !self.set.battery_every.is_zero()
            && now.saturating_sub(self.last_read_at) >= self.set.battery_every
    }

    /// True when a reading due at `now` should be taken even if it does not fit the step's
    /// idle time: it waited a whole period more (a link too slow for the idle time).
    pub fn battery_overdue(&self, now: Duration) -> bool {
        now.saturating_sub(self.last_read_at) >= self.set.battery_every * 2
    }

    /// How much idle time a reading needs: one and a half times the last one took, or
    /// `guess` before any was timed.
    pub fn read_margin(&self, guess: Duration) -> Duration {
        self.read_time.map_or(guess, |t| t + t / 2)
    }

    /// A periodic reading taken from `t0` to `t1`, with the motors driving.
    pub fn battery_read(&mut self, t0: Duration, t1: Duration, mv: u16) -> BatteryNote {
        self.last_read_at = t1;
        self.read_time = Some(t1.saturating_sub(t0));
        self.note(mv, false)
    }

    fn note(&mut self, mv: u16, at_rest: bool) -> BatteryNote {
        self.reads += 1;
        self.last = Some(mv);
        self.min = Some(self.min.map_or(mv, |m| m.min(mv)));
        let low = mv < self.set.battery_low_mv;
        let warn = low && !self.low;
        self.low = low;
        if warn {
            self.low_warnings += 1;
        }
        let floor = self.set.battery_floor_mv;
        self.under_floor = if mv < floor { self.under_floor + 1 } else { 0 };
        let stop = self.under_floor >= if at_rest { 1 } else { 2 };
        if stop && self.stop.is_none() {
            let how = if at_rest {
                "at set-up, motors still".to_string()
            } else {
                format!("{} readings in a row while driving", self.under_floor)
            };
            self.stop = Some(ExitReason::BatteryLow(format!(
                "battery at {mv} mV, under the floor of {floor} mV ({how}; lowest {} mV)",
                self.min.unwrap_or(mv)
            )));
        }
        BatteryNote {
            mv,
            low,
            warn,
            under_floor: mv < floor,
            stop,
        }
    }

    /// A step closed: `step` drove `powers` (left, right) and the wheels turned `deltas`.
    /// Returns the "robot stuck" detail when this step completes a stalled series.
    pub fn step_done(
        &mut self,
        step: u64,
        action: &str,
        powers: (i8, i8),
        deltas: (i32, i32),
    ) -> Option<String> {
        let n = self.set.stuck_steps;
        let wheels = [(powers.0, deltas.0), (powers.1, deltas.1)];
        if n == 0 || wheels.iter().all(|(p, _)| *p == 0) {
            return None;
        }
        let stalled = wheels
            .iter()
            .filter(|(p, _)| *p != 0)
            .all(|(_, d)| d.abs() < STUCK_MAX_DEG);
        if !stalled {
            self.stalled = 0;
            return None;
        }
        if self.stalled == 0 {
            self.stalled_from = step;
        }
        self.stalled += 1;
        if self.stalled < n || self.stop.is_some() {
            return None;
        }
        self.stuck_events += 1;
        let detail = format!(
            "the wheels did not turn in {n} powered steps in a row (steps {}–{step}, steps with both powers 0 not counted; last '{action}' at {}/{}, turned {}°/{}°): a jammed wheel or gear, a robot wedged by its wheels, an unplugged motor or a flat battery",
            self.stalled_from, powers.0, powers.1, deltas.0, deltas.1
        );
        self.stop = Some(ExitReason::Stuck(detail.clone()));
        Some(detail)
    }

    /// The wheels' series starts again (a fresh observation: the robot may have been moved).
    pub fn restart_wheels(&mut self) {
        self.stalled = 0;
    }

    /// The stop a health check asks for, if any.
    pub fn stop_due(&self) -> Option<&ExitReason> {
        self.stop.as_ref()
    }

    /// The last reading, mV.
    pub fn last_mv(&self) -> Option<u16> {
        self.last
    }

    /// True while the last reading is under the low-battery threshold.
    pub fn low(&self) -> bool {
        self.low
    }

    /// The summary's health record.
    pub fn summary(&self) -> HealthSummary {
        HealthSummary {
            battery_mv_first: self.first,
            battery_mv_last: self.last,
            battery_mv_min: self.min,
            battery_reads: self.reads,
            low_battery_warnings: self.low_warnings,
            battery_low_mv: self.set.battery_low_mv,
            battery_floor_mv: self.set.battery_floor_mv,
            stuck_events: self.stuck_events,
            stuck_steps: self.set.stuck_steps,
            stop_reason: self.stop.as_ref().map(|r| r.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn health(floor: u16, stuck: u32) -> Health {
        Health::new(HealthSettings {
            battery_floor_mv: floor,
            stuck_steps: stuck,
            ..HealthSettings::default()
        })
    }

    fn s(n: u64) -> Duration {
        Duration::from_secs(n)
    }

    #[test]
    fn readings_are_due_every_period_from_the_set_up_one() {
        let mut h = health(6100, 20);
        h.at_setup(s(1), Some(8400));
        assert!(!h.battery_due(s(60)));
        assert!(h.battery_due(s(61)));
        h.battery_read(s(61), s(61), 8300);
        assert!(!h.battery_due(s(120)));
        assert!(h.battery_due(s(121)));
        assert!(!h.battery_overdue(s(180)));
        assert!(h.battery_overdue(s(181)));
    }

    #[test]
    fn a_low_battery_warns_once_per_fall_and_the_floor_needs_two_readings_while_driving() {
        let mut h = health(6100, 20);
        assert!(!h.at_setup(s(0), Some(6600)).unwrap().low);
        let n = h.battery_read(s(60), s(60), 6450);
        assert!(n.low && n.warn && !n.stop);
        let n = h.battery_read(s(120), s(120), 6400);
        assert!(n.low && !n.warn);
        // Back above (a stop action, no load), then under again: a second warning.
        assert!(!h.battery_read(s(180), s(180), 6520).low);
        assert!(h.battery_read(s(240), s(240), 6300).warn);
        assert_eq!(h.summary().low_battery_warnings, 2);
        // One reading under the floor can be a sag under load; two in a row stop.
        assert!(!h.battery_read(s(300), s(300), 6050).stop);
        assert!(!h.battery_read(s(360), s(360), 6150).stop);
        assert!(!h.battery_read(s(420), s(420), 6090).stop);
        assert!(h.stop_due().is_none());
        assert!(h.battery_read(s(480), s(480), 6080).stop);
        let sum = h.summary();
        assert_eq!(
            (
                sum.battery_mv_first,
                sum.battery_mv_last,
                sum.battery_mv_min
            ),
            (Some(6600), Some(6080), Some(6050))
        );
        assert_eq!(sum.battery_reads, 9);
        assert!(matches!(h.stop_due(), Some(ExitReason::BatteryLow(d)) if d.contains("6080 mV")));
    }

    #[test]
    fn one_reading_under_the_floor_at_set_up_is_enough() {
        let mut h = health(6100, 20);
        assert!(h.at_setup(s(0), Some(5900)).unwrap().stop);
        assert!(h.stop_due().is_some());
        let mut off = health(0, 20);
        assert!(!off.at_setup(s(0), Some(5900)).unwrap().stop);
    }

    #[test]
    fn powered_wheels_that_do_not_turn_are_stuck_after_n_steps() {
        let mut h = health(6100, 3);
        assert!(h.step_done(0, "forward", (80, 80), (0, 0)).is_none());
        assert!(h.step_done(1, "left turn", (-80, 80), (1, -2)).is_none());
        let d = h.step_done(2, "forward", (80, 80), (0, 0)).unwrap();
        assert!(d.contains("steps 0–2"), "{d}");
        assert!(matches!(h.stop_due(), Some(ExitReason::Stuck(_))));
        assert_eq!(h.summary().stuck_events, 1);
    }

    #[test]
    fn the_stop_action_neither_counts_nor_breaks_a_stalled_series() {
        let mut h = health(6100, 3);
        for step in 0..50 {
            assert!(h.step_done(step, "stop", (0, 0), (0, 0)).is_none());
        }
        assert!(h.step_done(50, "forward", (80, 80), (0, 0)).is_none());
        assert!(h.step_done(51, "stop", (0, 0), (0, 0)).is_none());
        assert!(h.step_done(52, "forward", (80, 80), (0, 0)).is_none());
        assert!(h.step_done(53, "forward", (80, 80), (0, 0)).is_some());
    }

    #[test]
    fn a_turning_wheel_breaks_the_series_and_an_unpowered_one_is_not_asked() {
        let mut h = health(6100, 2);
        assert!(h.step_done(0, "forward", (80, 80), (0, 0)).is_none());
        // Slipping against a wall: the tachos still turn.
        assert!(h.step_done(1, "forward", (80, 80), (60, 58)).is_none());
        assert!(h.step_done(2, "forward", (80, 80), (0, 0)).is_none());
        h.restart_wheels();
        assert!(h.step_done(3, "forward", (80, 80), (0, 0)).is_none());
        // A pivot on the left wheel: only the powered right wheel is asked.
        assert!(h.step_done(4, "pivot", (0, 60), (0, 70)).is_none());
        assert!(h.step_done(5, "pivot", (0, 60), (50, 0)).is_none());
        assert!(h.step_done(6, "pivot", (0, 60), (50, 0)).is_some());
        let mut off = health(6100, 0);
        for step in 0..100 {
            assert!(off.step_done(step, "forward", (80, 80), (0, 0)).is_none());
        }
    }
}
