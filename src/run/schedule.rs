//! The step schedule: fixed boundaries `t0 + k·period`, when to begin each observation so it
//! completes at the boundary, what counts as an overrun and how the schedule restarts after
//! one. Plain arithmetic on instants of the run's clock; no clock is read here.
//!
//! # The rules
//! * **Lead**: an observation begins `lead` before the boundary, where lead is the slowest
//!   of the last [`RECENT`] observations (begin to finish) plus 20 %, at most [`MARGIN_MAX`]
//!   (the action is chosen from what the observation latched at its begin, so every
//!   millisecond of lead is a millisecond of sense-to-act gap: over Bluetooth a fifth of a
//!   150 ms observation was 30 ms of gap spent waiting for the boundary), or the head start
//!   before any was measured, and never more than 4/5 of the period (the
//!   drive must come first: the sonar's transfer latches the distance, and s′ must see where
//!   this step's action took the robot).
//! * **Overrun**: a step whose observation finished more than 10 % of a period after its
//!   boundary. The schedule then restarts from the moment the step closed (no burst of short
//!   steps to catch up); otherwise the next boundary is exactly one period on.
//! * **Head start**: the sonar's LSWRITE goes out this long before the rest of the
//!   observation, so that its I²C transfer is done when the LSREAD arrives. A pipelined LSREAD
//!   can overtake the transfer by as much as one request's delay differs from the next one's,
//!   so the head start begins at [`SONAR_HEAD_START`] plus the link's request jitter
//!   ([`Schedule::set_link_jitter`]; [`HEAD_START_INITIAL`], Bluetooth's, until it is known)
//!   and then adapts, never below [`SONAR_HEAD_START`]: every LSREAD that still found the
//!   transfer running adds [`HEAD_START_STEP_UP`] (such a read costs a whole extra reply wait,
//!   and the slowest observation sets the lead of the next [`RECENT`]), every
//!   [`HEAD_START_CALM`] observations without one take a millisecond back. Starting short and
//!   growing on late reads would cost an overrun per late read early in every run.
//! * **Warnings** about overruns come at most once per [`WARN_EVERY`] steps (10 s real time),
//!   the first one always.

use std::collections::VecDeque;
use std::time::Duration;

use crate::brick::SONAR_HEAD_START;

/// How many recent observations decide the lead.
pub const RECENT: usize = 16;

/// The most the lead adds to the slowest recent observation.
pub const MARGIN_MAX: Duration = Duration::from_millis(1);

/// Steps between two overrun warnings.
pub const WARN_EVERY: u64 = 40;

/// What one late sonar read adds to the head start.
pub const HEAD_START_STEP_UP: Duration = Duration::from_millis(3);

/// On-time sonar reads after which the head start shrinks by a millisecond.
pub const HEAD_START_CALM: u32 = 200;

/// The head start before the link is known: [`SONAR_HEAD_START`] plus Bluetooth's request
/// jitter (10–20 ms request delays, protocol reference Part II §7).
pub const HEAD_START_INITIAL: Duration = Duration::from_millis(16);

/// The longest head start: a fifth of a thesis step.
pub const HEAD_START_MAX: Duration = Duration::from_millis(50);

/// Where the schedule stands.
#[derive(Debug, Clone)]
pub struct Schedule {
    /// The current step's boundary (its start).
    boundary: Duration,
    /// When the previous step closed.
    last_end: Duration,
    /// Begin-to-finish times of the last few observations.
    recent: VecDeque<Duration>,
    /// Step of the last overrun warning.
    warned_at: u64,
    /// Head start beyond [`SONAR_HEAD_START`].
    extra_head: Duration,
    /// Sonar reads on time since the head start last changed.
    calm: u32,
    /// The observation begins with the sonar's LSWRITE and waits for its transfer (the
    /// pipelined plan); read one at a time, the brick begins the sonar inside the finish.
    sonar_ahead: bool,
}

impl Default for Schedule {
    fn default() -> Self {
        Self {
            boundary: Duration::ZERO,
            last_end: Duration::ZERO,
            recent: VecDeque::new(),
            warned_at: 0,
            extra_head: HEAD_START_INITIAL - SONAR_HEAD_START,
            calm: 0,
            sonar_ahead: true,
        }
    }
}

impl Schedule {
    /// Start (or restart) from `now`: after a fresh observation (start, pause, reconnection).
    pub fn restart(&mut self, now: Duration) {
        self.boundary = now;
        self.last_end = now;
    }

    /// Remember how long an observation took, for the lead of the next ones.
    pub fn note_observe(&mut self, d: Duration) {
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(d);
    }

    /// How long before finishing an observation to begin it (see the module's rules); zero
    /// when the sonar is not begun ahead.
    pub fn head_start(&self) -> Duration {
        if self.sonar_ahead {
            self.sonar_head_start()
        } else {
            Duration::ZERO
        }
    }

    fn sonar_head_start(&self) -> Duration {
        SONAR_HEAD_START + self.extra_head
    }

    /// Whether observations begin with the sonar's LSWRITE ahead of the reads (the
    /// pipelined plan) or are read one at a time from the begin ([`crate::brick::Brick`]
    /// then begins the sonar behind the wheels' read).
    pub fn set_sonar_ahead(&mut self, ahead: bool) {
        self.sonar_ahead = ahead;
    }

    /// Begin the head start at [`SONAR_HEAD_START`] plus `jitter`, the link's request jitter
    /// ([`crate::link::Link::request_jitter`]).
    pub fn set_link_jitter(&mut self, jitter: Duration) {
        self.extra_head = jitter.min(HEAD_START_MAX - SONAR_HEAD_START);
        self.calm = 0;
    }

    /// Whether the observation's first LSREAD found the sonar's transfer still running.
    pub fn note_sonar(&mut self, late: bool) {
        if late {
            self.extra_head =
                (self.extra_head + HEAD_START_STEP_UP).min(HEAD_START_MAX - SONAR_HEAD_START);
            self.calm = 0;
            return;
        }
        self.calm += 1;
        if self.calm >= HEAD_START_CALM {
            self.extra_head = self.extra_head.saturating_sub(Duration::from_millis(1));
            self.calm = 0;
        }
    }

    /// The boundary the current step ends at.
    pub fn end(&self, period: Duration) -> Duration {
        self.boundary + period
    }

    /// How long before the boundary the observation begins.
    pub fn lead(&self, period: Duration) -> Duration {
        let slowest = self.recent.iter().max().copied();
        slowest
            .map_or(self.sonar_head_start(), |d| d + (d / 5).min(MARGIN_MAX))
            .min(period * 4 / 5)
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
    fn lead_is_the_head_start_until_something_was_measured() {
        let s = Schedule::default();
        assert_eq!(s.lead(P), HEAD_START_INITIAL);
        assert_eq!(s.begin_at(P), P - HEAD_START_INITIAL);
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
    fn the_head_start_grows_with_late_sonar_reads_and_shrinks_when_calm() {
        let mut s = Schedule::default();
        assert_eq!(s.head_start(), HEAD_START_INITIAL);
        s.note_sonar(true);
        s.note_sonar(true);
        let grown = HEAD_START_INITIAL + HEAD_START_STEP_UP * 2;
        assert_eq!(s.head_start(), grown);
        for _ in 0..HEAD_START_CALM - 1 {
            s.note_sonar(false);
        }
        assert_eq!(s.head_start(), grown, "not calm for long enough");
        s.note_sonar(false);
        assert_eq!(s.head_start(), grown - ms(1));
        // A late read starts the count again.
        s.note_sonar(true);
        for _ in 0..HEAD_START_CALM - 1 {
            s.note_sonar(false);
        }
        assert_eq!(s.head_start(), grown - ms(1) + HEAD_START_STEP_UP);
        for _ in 0..100 {
            s.note_sonar(true);
        }
        assert_eq!(s.head_start(), HEAD_START_MAX);
        for _ in 0..HEAD_START_CALM * 100 {
            s.note_sonar(false);
        }
        assert_eq!(s.head_start(), SONAR_HEAD_START, "never below the floor");
    }

    #[test]
    fn the_head_start_begins_with_the_links_jitter() {
        let mut s = Schedule::default();
        s.set_link_jitter(Duration::from_micros(500));
        assert_eq!(
            s.head_start(),
            SONAR_HEAD_START + Duration::from_micros(500)
        );
        s.set_link_jitter(Duration::ZERO);
        assert_eq!(s.head_start(), SONAR_HEAD_START);
        s.set_link_jitter(ms(500));
        assert_eq!(s.head_start(), HEAD_START_MAX);
    }

    #[test]
    fn read_one_at_a_time_the_finish_follows_the_begin_at_once() {
        let mut s = Schedule::default();
        s.set_sonar_ahead(false);
        assert_eq!(s.head_start(), Duration::ZERO);
        assert_eq!(s.lead(P), HEAD_START_INITIAL, "the first lead is unchanged");
        s.set_sonar_ahead(true);
        assert_eq!(s.head_start(), HEAD_START_INITIAL);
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
