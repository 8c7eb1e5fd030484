//! The step schedule: fixed boundaries `t0 + k·period`, when to begin each observation so it
//! completes at the boundary, what counts as an overrun and how the schedule restarts after
//! one. Plain arithmetic on instants of the run's clock; no clock is read here.
//!
//! # The rules
//! * **Lead**: an observation begins `lead` before the boundary, where lead is the slowest
//!   of the last [`RECENT`] observations (begin to finish) plus 20 %, at most [`MARGIN_MAX`]
//!   (the action is chosen from what the observation latched, so every millisecond of lead
//!   beyond the observation's own time is a millisecond of sense-to-act gap spent waiting for
//!   the boundary: over Bluetooth a fifth of a 150 ms observation was 30 ms of it), zero
//!   before any was measured, and never more than 4/5 of the period (the drive must come
//!   first: s′ must see where this step's action took the robot).
//! * **Lead in real time** ([`Lead::Adaptive`], on a wall clock): the slowest of the last
//!   [`RECENT_WALL`] observations plus a margin that follows what was measured: a quarter of
//!   their spread (slowest minus fastest) or the fixed margin above, whichever is more, plus
//!   the most any of the last [`RECENT`] step observations outlasted their lead; the margin
//!   is at most [`ADAPTIVE_MARGIN_MAX`], the lead still at most 4/5 of the period. Why: an
//!   observation of three round trips over Bluetooth varies by tens of milliseconds (six
//!   independent link delays), and about one in seventeen outlasts the slowest of the sixteen
//!   before it; finishing late moves that step's close and the next one's period by as much
//!   (a p99 of 6–8 ms off the 250 ms period). The margin costs sense-to-act gap, a few
//!   milliseconds where the observations vary little. A virtual clock (the sim, a replay)
//!   keeps the fixed rule: its recorded runs and learning results were made with it.
//! * **Warm-up** ([`Lead::AdaptiveWarmUp`], what a wall clock gets): the adaptive rule, with
//!   the spread's part of the margin scaled by [`RECENT_WALL`] / n while only n < RECENT_WALL
//!   observations were measured. Why: the slowest of n is outlasted by the next one about
//!   once in n + 1, so the first steps of a run were the likeliest to end late (a run's eighth
//!   observation, 140 ms after seven of 100–131 ms, closed 5 ms late and made the run's p99).
//!   Scaled so, the margin is the full window's once the window is full.
//! * **Overrun**: a step whose observation finished more than 10 % of a period after its
//!   boundary. The schedule then restarts from the moment the step closed (no burst of short
//!   steps to catch up); otherwise the next boundary is exactly one period on.
//! * No head start: every plan sends the sonar's LSWRITE inside the observation itself
//!   (nxt-learn's `Brick::observe`), so the observation is one piece.
//! * **Warnings** about overruns come at most once per [`WARN_EVERY`] steps (10 s real time),
//!   the first one always.

use std::collections::VecDeque;
use std::time::Duration;

/// How many recent observations decide the lead.
pub const RECENT: usize = 16;

/// The most the lead adds to the slowest recent observation.
pub const MARGIN_MAX: Duration = Duration::from_millis(1);

/// How many recent observations decide the adaptive lead's slowest and spread.
pub const RECENT_WALL: usize = 32;

/// The most the adaptive lead adds to the slowest recent observation.
pub const ADAPTIVE_MARGIN_MAX: Duration = Duration::from_millis(25);

/// How the lead is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lead {
    /// The slowest of the last [`RECENT`] observations plus at most [`MARGIN_MAX`]: the
    /// virtual clock's rule, with which every recorded run and learning result was made.
    #[default]
    Fixed,
    /// The slowest of the last [`RECENT_WALL`] plus a margin that follows their spread and
    /// how late the recent ones finished (see the module's rules). Real-time runs recorded
    /// before [`Lead::AdaptiveWarmUp`] were made with it, and replay with it.
    Adaptive,
    /// [`Lead::Adaptive`] with a wider margin while its window fills (the module's
    /// warm-up rule): a wall clock's.
    AdaptiveWarmUp,
}

impl Lead {
    /// The adaptive rule's name in a trace header (`lead`); the fixed rule is the absent
    /// field.
    pub const ADAPTIVE_NAME: &'static str = "adaptive";
    /// The warm-up rule's name in a trace header.
    pub const WARM_UP_NAME: &'static str = "adaptive-warm-up";

    /// The rule a trace header's `lead` names.
    pub fn from_header(name: Option<&str>) -> Result<Self, String> {
        match name {
            None => Ok(Lead::Fixed),
            Some(Self::ADAPTIVE_NAME) => Ok(Lead::Adaptive),
            Some(Self::WARM_UP_NAME) => Ok(Lead::AdaptiveWarmUp),
            Some(other) => Err(format!(
                "the trace header's lead is {other:?}; this build knows \"{}\" and \"{}\" (or no lead, the fixed rule)",
                Self::ADAPTIVE_NAME,
                Self::WARM_UP_NAME
            )),
        }
    }

    /// The header's `lead` for this rule.
    pub fn header_name(self) -> Option<String> {
        match self {
            Lead::Fixed => None,
            Lead::Adaptive => Some(Self::ADAPTIVE_NAME.to_string()),
            Lead::AdaptiveWarmUp => Some(Self::WARM_UP_NAME.to_string()),
        }
    }

    /// True for the rules of a wall clock, which follow the observations' spread.
    fn adaptive(self) -> bool {
        self != Lead::Fixed
    }
}

/// Steps between two overrun warnings.
pub const WARN_EVERY: u64 = 40;

/// Where the schedule stands.
#[derive(Debug, Clone, Default)]
pub struct Schedule {
    /// The current step's boundary (its start).
    boundary: Duration,
    /// When the previous step closed.
    last_end: Duration,
    /// Begin-to-finish times of the last few observations.
    recent: VecDeque<Duration>,
    /// Step of the last overrun warning.
    warned_at: u64,
    /// How the lead is set.
    rule: Lead,
    /// How far each of the last few step observations outlasted the lead it was given (zero
    /// when it did not); only the adaptive lead keeps them.
    late: VecDeque<Duration>,
}

impl Schedule {
    /// A schedule whose lead is set by `rule`.
    pub fn with_lead(rule: Lead) -> Self {
        Self {
            rule,
            ..Self::default()
        }
    }

    /// How the lead is set.
    pub fn lead_rule(&self) -> Lead {
        self.rule
    }

    /// Start (or restart) from `now`: after a fresh observation (start, pause, reconnection).
    pub fn restart(&mut self, now: Duration) {
        self.boundary = now;
        self.last_end = now;
    }

    /// Remember how long an observation took, for the lead of the next ones.
    pub fn note_observe(&mut self, d: Duration) {
        let keep = if self.rule.adaptive() {
            RECENT_WALL
        } else {
            RECENT
        };
        if self.recent.len() == keep {
            self.recent.pop_front();
        }
        self.recent.push_back(d);
    }

    /// Remember how long a step's observation took (`d`, begun `lead(period)` before its
    /// boundary): for the lead of the next ones, and how far it outlasted its lead for the
    /// adaptive margin. Only the observation's own overshoot counts: a begin delayed by the
    /// drive or a late wake-up is not made up by beginning earlier.
    pub fn note_step_observe(&mut self, d: Duration, period: Duration) {
        if self.rule.adaptive() {
            if self.late.len() == RECENT {
                self.late.pop_front();
            }
            self.late.push_back(d.saturating_sub(self.lead(period)));
        }
        self.note_observe(d);
    }

    /// The boundary the current step ends at.
    pub fn end(&self, period: Duration) -> Duration {
        self.boundary + period
    }

    /// How long before the boundary the observation begins.
    pub fn lead(&self, period: Duration) -> Duration {
        let Some(slowest) = self.recent.iter().max().copied() else {
            return Duration::ZERO;
        };
        let fixed = (slowest / 5).min(MARGIN_MAX);
        if !self.rule.adaptive() {
            return (slowest + fixed).min(period * 4 / 5);
        }
        let fastest = self.recent.iter().min().copied().unwrap_or(slowest);
        let mut spread = (slowest - fastest) / 4;
        if self.rule == Lead::AdaptiveWarmUp {
            // `recent` holds 1..=RECENT_WALL here, so the factor is at least 1.
            let n = self.recent.len() as u32;
            spread = spread * RECENT_WALL as u32 / n;
        }
        let late = self.late.iter().max().copied().unwrap_or_default();
        let margin = (fixed.max(spread) + late).min(ADAPTIVE_MARGIN_MAX);
        (slowest + margin).min(period * 4 / 5)
    }

    /// When the current step's observation begins.
    pub fn begin_at(&self, period: Duration) -> Duration {
        self.end(period).saturating_sub(self.lead(period))
    }

    /// True when an observation that finished at `done` makes the step ending at `end` an
    /// overrun.
    pub fn is_overrun(done: Duration, end: Duration, period: Duration) -> bool {
        done > end + period / 10
    }

    /// Close the step ending at `end` at `now`; returns the measured period (since the
    /// previous close). The next boundary is `end`, or `now` after an overrun.
    pub fn close(&mut self, now: Duration, end: Duration, overrun: bool) -> Duration {
        let measured = now.saturating_sub(self.last_end);
        self.last_end = now;
        self.boundary = if overrun { now } else { end };
        measured
    }

    /// Whether the overrun at `step` (the `overruns`-th) is worth a warning; remembers it.
    pub fn warn_due(&mut self, step: u64, overruns: u64) -> bool {
        if overruns == 1 || step >= self.warned_at + WARN_EVERY {
            self.warned_at = step;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_millis(250);

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn before_anything_was_measured_the_observation_begins_at_the_boundary() {
        let s = Schedule::default();
        assert_eq!(s.lead(P), Duration::ZERO);
        assert_eq!(s.begin_at(P), P);
    }

    #[test]
    fn lead_is_the_slowest_of_the_last_sixteen_plus_a_margin() {
        let mut s = Schedule::default();
        s.note_observe(ms(20));
        for _ in 0..15 {
            s.note_observe(ms(10));
        }
        assert_eq!(s.lead(P), ms(20) + MARGIN_MAX);
        // The 20 ms one falls out of the window with the 17th observation.
        s.note_observe(ms(10));
        assert_eq!(s.lead(P), ms(10) + MARGIN_MAX);
    }

    #[test]
    fn the_margin_is_a_fifth_of_a_short_observation_and_at_most_the_cap() {
        let mut s = Schedule::default();
        s.note_observe(Duration::from_micros(2500));
        assert_eq!(
            s.lead(P),
            Duration::from_micros(3000),
            "a fifth, under the cap"
        );
        s.note_observe(ms(150));
        assert_eq!(s.lead(P), ms(150) + MARGIN_MAX, "the cap, not 30 ms");
    }

    #[test]
    fn lead_is_capped_at_four_fifths_of_the_period() {
        let mut s = Schedule::default();
        s.note_observe(ms(400));
        assert_eq!(s.lead(P), ms(200));
        s.restart(ms(1000));
        assert_eq!(s.begin_at(P), ms(1050));
    }

    #[test]
    fn an_overrun_is_more_than_a_tenth_of_a_period_late() {
        let end = ms(500);
        assert!(!Schedule::is_overrun(end + ms(25), end, P));
        assert!(Schedule::is_overrun(
            end + ms(25) + Duration::from_micros(1),
            end,
            P
        ));
    }

    #[test]
    fn boundaries_stay_fixed_and_restart_from_now_after_an_overrun() {
        let mut s = Schedule::default();
        s.restart(ms(100));
        let end = s.end(P);
        assert_eq!(end, ms(350));
        // Closed a little late without an overrun: the next boundary is still fixed.
        assert_eq!(s.close(ms(352), end, false), ms(252));
        assert_eq!(s.end(P), ms(600));
        // An overrun: the schedule restarts from the close.
        assert_eq!(s.close(ms(900), ms(600), true), ms(548));
        assert_eq!(s.end(P), ms(1150));
    }

    fn adaptive() -> Schedule {
        Schedule::with_lead(Lead::Adaptive)
    }

    #[test]
    fn the_adaptive_lead_adds_a_quarter_of_the_spread() {
        let mut s = adaptive();
        for d in [100, 140, 120] {
            s.note_observe(ms(d));
        }
        // Slowest 140, fastest 100: a quarter of the 40 ms spread, more than the fixed 1 ms.
        assert_eq!(s.lead(P), ms(150));
        // The fixed rule, on the same observations.
        let mut f = Schedule::default();
        for d in [100, 140, 120] {
            f.note_observe(ms(d));
        }
        assert_eq!(f.lead(P), ms(141));
    }

    #[test]
    fn the_warm_up_widens_the_spread_margin_until_the_window_is_full() {
        // Seven observations of 100–131 ms: a quarter of the 31 ms spread is 7.75 ms, scaled
        // by 32/7 while the window fills (35.4 ms), then capped at 25 ms.
        let seven = [100, 131, 110, 120, 105, 125, 115];
        let mut warm = Schedule::with_lead(Lead::AdaptiveWarmUp);
        let mut plain = adaptive();
        for d in seven {
            warm.note_observe(ms(d));
            plain.note_observe(ms(d));
        }
        let quarter = ms(31) / 4;
        assert_eq!(plain.lead(P), ms(131) + quarter);
        assert_eq!(warm.lead(P), ms(131) + ADAPTIVE_MARGIN_MAX);
        // Sixteen of them: twice the quarter.
        for d in [100, 131, 110, 120, 105, 125, 115, 100, 131] {
            warm.note_observe(ms(d));
        }
        assert_eq!(warm.lead(P), ms(131) + quarter * 2);
        // A full window: the plain rule's margin.
        for _ in 0..RECENT_WALL {
            warm.note_observe(ms(100));
        }
        warm.note_observe(ms(131));
        plain = adaptive();
        for _ in 0..RECENT_WALL {
            plain.note_observe(ms(100));
        }
        plain.note_observe(ms(131));
        assert_eq!(warm.lead(P), plain.lead(P));
        assert_eq!(warm.lead(P), ms(131) + quarter);
    }

    #[test]
    fn each_rule_is_read_back_from_the_name_it_records() {
        for rule in [Lead::Fixed, Lead::Adaptive, Lead::AdaptiveWarmUp] {
            let name = rule.header_name();
            assert_eq!(Lead::from_header(name.as_deref()), Ok(rule), "{rule:?}");
        }
        let e = Lead::from_header(Some("later")).unwrap_err();
        assert!(
            e.contains("\"later\"") && e.contains("adaptive-warm-up"),
            "{e}"
        );
    }

    #[test]
    fn the_adaptive_lead_keeps_the_fixed_margin_where_observations_vary_little() {
        let mut s = adaptive();
        s.note_observe(ms(20));
        s.note_observe(ms(21));
        assert_eq!(s.lead(P), ms(21) + MARGIN_MAX);
    }

    #[test]
    fn an_observation_that_outlasts_its_lead_raises_the_adaptive_margin_by_as_much() {
        let mut s = adaptive();
        s.note_observe(ms(100));
        assert_eq!(s.lead(P), ms(101));
        // 107 ms against a lead of 101: 6 ms over, added to the margin on top of a quarter of
        // the new 7 ms spread.
        s.note_step_observe(ms(107), P);
        let spread = ms(7) / 4;
        assert_eq!(s.lead(P), ms(107) + spread + ms(6));
        // Within their lead for the next sixteen: the overshoot falls out of the window.
        for _ in 0..RECENT {
            s.note_step_observe(ms(100), P);
        }
        assert_eq!(s.lead(P), ms(107) + spread);
        // The fixed rule ignores overshoots.
        let mut f = Schedule::default();
        f.note_observe(ms(100));
        f.note_step_observe(ms(107), P);
        assert_eq!(f.lead(P), ms(107) + MARGIN_MAX);
    }

    #[test]
    fn the_adaptive_margin_and_lead_are_bounded() {
        let mut s = adaptive();
        s.note_observe(ms(60));
        s.note_step_observe(ms(140), P);
        // 60 ms over a lead of 61 + a quarter of the 80 ms spread: more than the cap.
        assert_eq!(s.lead(P), ms(140) + ADAPTIVE_MARGIN_MAX);
        s.note_observe(ms(400));
        assert_eq!(s.lead(P), ms(200));
    }

    #[test]
    fn the_adaptive_lead_looks_at_the_last_thirty_two() {
        let mut s = adaptive();
        s.note_observe(ms(50));
        for _ in 0..RECENT_WALL - 1 {
            s.note_observe(ms(20));
        }
        assert_eq!(s.lead(P), ms(50) + ms(30) / 4);
        s.note_observe(ms(20));
        assert_eq!(s.lead(P), ms(20) + MARGIN_MAX);
    }

    #[test]
    fn overrun_warnings_are_rate_limited() {
        let mut s = Schedule::default();
        assert!(s.warn_due(5, 1));
        assert!(!s.warn_due(6, 2));
        assert!(!s.warn_due(44, 3));
        assert!(s.warn_due(45, 4));
        assert!(!s.warn_due(84, 5));
    }
}
