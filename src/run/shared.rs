//! One agent shared by the runs of a fleet (`--share experience`): every brick's transitions
//! update it and every brick acts from it.
//!
//! The agent lives in a [`SharedAgent`]. A run holds a [`Seat`] at it and runs its loop in
//! turns: a turn is what its driver does between two waits on its clock (a drive and the
//! step's close, or an observation), and for the turn the agent is swapped into the run's step
//! machine, so learning, acting, checkpoints and `q.json` all see the one agent. No two turns
//! overlap.
//!
//! On virtual clocks (`--speed max`) the turns are *ordered*: the next turn goes to the run
//! whose clock wakes first, ties to the lower brick index, and only once every run of the
//! fleet is waiting. All bricks share the 250 ms schedule, so the updates of a step boundary
//! apply brick by brick and a fleet run is a pure function of its seeds: it replays byte for
//! byte. On wall clocks a run takes its turn when its deadline comes (arrival order). Either
//! way each turn that changed the agent records a `shared` event (`agent step N`, the agent's
//! update count after it) in that brick's trace, so the order of the updates is on record.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::driver::Driver;
use super::types::{RunError, RunSummary};
use crate::learn::Agent;

/// Where one brick's run stands, as its turns see it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SeatState {
    /// Setting up (not yet asking for a turn): an ordered turn waits for it.
    Starting,
    /// Asking for the turn that starts at this time on its clock.
    Waiting(Duration),
    /// Between turns, not asking yet (on a wall clock: sleeping until its deadline).
    Away,
    /// Taking its turn.
    Running,
    /// Gone (finished, failed or never started).
    Left,
}

#[derive(Debug)]
struct State {
    agent: Agent,
    seats: Vec<SeatState>,
    /// Turns so far that changed the agent (learned, or drew from its RNG to act).
    turns: u64,
    /// A replay of a fleet that took its turns in arrival order: per seat, the numbers of
    /// the agent-changing turns it took, as its trace recorded them.
    script: Option<Vec<VecDeque<u64>>>,
}

/// The agent a fleet shares, and the turns at it (see the module doc).
#[derive(Debug)]
pub struct SharedAgent {
    ordered: bool,
    state: Mutex<State>,
    turn: Condvar,
}

impl SharedAgent {
    /// An agent shared by `bricks` runs; `ordered` for runs on virtual clocks.
    pub fn new(agent: Agent, bricks: usize, ordered: bool) -> Arc<Self> {
        Arc::new(Self {
            ordered,
            state: Mutex::new(State {
                agent,
                seats: vec![SeatState::Starting; bricks],
                turns: 0,
                script: None,
            }),
            turn: Condvar::new(),
        })
    }

    /// For a replay, on virtual clocks, of a fleet whose turns came in arrival order:
    /// `script[i]` numbers the agent-changing turns brick i took (its trace's `shared`
    /// events), and a brick's turn waits until every turn numbered before its next has been
    /// taken. Its other turns (observations) do not touch the agent and go in clock order.
    pub fn scripted(agent: Agent, script: Vec<Vec<u64>>) -> Arc<Self> {
        let bricks = script.len();
        Arc::new(Self {
            ordered: true,
            state: Mutex::new(State {
                agent,
                seats: vec![SeatState::Starting; bricks],
                turns: 0,
                script: Some(script.into_iter().map(VecDeque::from).collect()),
            }),
            turn: Condvar::new(),
        })
    }

    /// Seat `index` (0-based brick index) at this agent.
    pub fn seat(self: &Arc<Self>, index: usize) -> Seat {
        Seat {
            shared: Arc::clone(self),
            index,
        }
    }

    /// A copy of the agent as it is now.
    pub fn agent(&self) -> Agent {
        self.lock().agent.clone()
    }

    /// Brick `index` is gone: its turns no longer hold the others up. Every way out of a run
    /// calls this (also one that failed before its first turn); calling it again is harmless.
    pub fn leave(&self, index: usize) {
        let mut st = self.lock();
        if let Some(s) = st.seats.get_mut(index) {
            *s = SeatState::Left;
        }
        drop(st);
        self.turn.notify_all();
    }

    // A poisoned lock only means a brick's thread panicked; the agent was swapped back or
    // is a whole agent either way.
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Block until it is `index`'s turn for a wake-up at `at`; the seat is then running.
    fn take_turn(&self, index: usize, at: Duration) {
        let mut st = self.lock();
        st.seats[index] = SeatState::Waiting(at);
        self.turn.notify_all();
        loop {
            if self.next(&st) == Some(index) {
                st.seats[index] = SeatState::Running;
                return;
            }
            st = self.turn.wait(st).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Whose turn it is, if anyone's yet.
    fn next(&self, st: &State) -> Option<usize> {
        let seats = &st.seats;
        if seats.contains(&SeatState::Running) {
            return None;
        }
        // Ordered, every seat must be asking (or gone) before the earliest goes; in arrival
        // order, the earliest deadline among those asking now goes, so none is passed over.
        if self.ordered && seats.contains(&SeatState::Starting) {
            return None;
        }
        seats
            .iter()
            .enumerate()
            .filter(|(i, _)| match &st.script {
                // A seat with none left may go: its remaining turns changed nothing.
                Some(script) => script[*i].front().is_none_or(|&n| n == st.turns + 1),
                None => true,
            })
            .filter_map(|(i, s)| match s {
                SeatState::Waiting(t) => Some((*t, i)),
                _ => None,
            })
            .min()
            .map(|(_, i)| i)
    }

    /// End `index`'s turn; ordered, it asks for the next at `at` at once (on a wall clock it
    /// asks when `at` has come).
    fn end_turn(&self, index: usize, at: Duration) {
        let mut st = self.lock();
        st.seats[index] = if self.ordered {
            SeatState::Waiting(at)
        } else {
            SeatState::Away
        };
        drop(st);
        self.turn.notify_all();
    }

    /// The running seat `index` changed the agent: the turn's number, after checking it
    /// against the script of a replay (a replay that parts from it is warned about: from
    /// there on its turns are in clock order).
    fn changed(&self, index: usize) -> u64 {
        let mut st = self.lock();
        st.turns += 1;
        let n = st.turns;
        if let Some(script) = st.script.as_mut() {
            match script[index].pop_front() {
                Some(m) if m == n => {}
                other => {
                    tracing::warn!(
                        "shared replay: brick {} changed the agent in turn {n}, recorded {other:?}; the replay parts from the recording here",
                        index + 1
                    );
                    st.script = None;
                }
            }
        }
        n
    }

    /// Swap the shared agent with `machine`'s (only by the running seat).
    fn swap(&self, driver: &mut Driver<'_>) {
        let mut st = self.lock();
        driver.machine.swap_agent(&mut st.agent);
    }
}

/// One run's place at a [`SharedAgent`] (set as [`super::RunConfig::seat`]).
#[derive(Debug, Clone)]
pub struct Seat {
    shared: Arc<SharedAgent>,
    index: usize,
}

impl Seat {
    /// The brick's index in its fleet (0-based).
    pub fn index(&self) -> usize {
        self.index
    }

    /// The agent this seat shares.
    pub fn shared(&self) -> &Arc<SharedAgent> {
        &self.shared
    }
}

/// Leaves the seat on every way out, a panic included, so the other bricks go on.
struct Leave<'a>(&'a Seat);

impl Drop for Leave<'_> {
    fn drop(&mut self) {
        self.0.shared.leave(self.0.index);
    }
}

/// The loop of a run whose driver was set up, in turns at `seat`'s agent, then its end.
pub(super) fn run_seated(
    mut driver: Driver<'_>,
    seat: &Seat,
    battery_mv: Option<u16>,
    started_utc: String,
    wall: Instant,
) -> Result<RunSummary, RunError> {
    let _leave = Leave(seat);
    let (shared, index) = (&seat.shared, seat.index);
    let mut wake: Option<Duration> = None;
    loop {
        let at = wake.unwrap_or_else(|| driver.now());
        if shared.ordered {
            shared.take_turn(index, at);
        } else {
            // On a wall clock the deadline comes first, then the turn: arrival order.
            driver.sleep_until(at);
            shared.take_turn(index, at);
        }
        shared.swap(&mut driver);
        // Compared whole: acting draws from the agent's RNG without learning anything.
        let before = driver.machine.agent().clone();
        if wake.is_some() {
            driver.wake_at(at);
        }
        let next = driver.slice();
        if driver.machine.agent() != &before {
            let turn = shared.changed(index);
            let steps = driver.machine.agent().steps();
            driver.trace_event(
                crate::trace::TraceEvent::Shared,
                &format!("agent step {steps}, turn {turn}"),
            );
        }
        match next {
            Some(t) => {
                shared.swap(&mut driver);
                shared.end_turn(index, t);
                wake = Some(t);
            }
            None => break,
        }
    }
    // Still this seat's turn: the run's outputs are written from the shared agent as it is
    // now, and the fleet keeps the agent itself (the machine's end work goes to a copy).
    let mut copy = driver.machine.agent().clone();
    shared.swap(&mut driver);
    driver.machine.swap_agent(&mut copy);
    driver.finish(battery_mv, started_utc, wall)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent() -> Agent {
        let params = crate::task::Task::load("wander1")
            .map(|t| t.learning().clone())
            .unwrap_or_else(|e| panic!("{e}"));
        Agent::new(4, 4, &params, 1)
    }

    fn next(s: &SharedAgent, seats: &[SeatState]) -> Option<usize> {
        let mut st = s.lock();
        st.seats = seats.to_vec();
        s.next(&st)
    }

    #[test]
    fn ordered_turns_go_to_the_earliest_clock_then_the_lowest_index() {
        let s = SharedAgent::new(agent(), 3, true);
        let mut seats = vec![
            SeatState::Waiting(Duration::from_millis(250)),
            SeatState::Starting,
            SeatState::Waiting(Duration::from_millis(250)),
        ];
        assert_eq!(
            next(&s, &seats),
            None,
            "a brick still setting up holds the turns"
        );
        seats[1] = SeatState::Waiting(Duration::from_millis(250));
        assert_eq!(next(&s, &seats), Some(0));
        seats[0] = SeatState::Waiting(Duration::from_millis(300));
        assert_eq!(next(&s, &seats), Some(1));
        seats[1] = SeatState::Left;
        assert_eq!(next(&s, &seats), Some(2));
        seats[2] = SeatState::Running;
        assert_eq!(next(&s, &seats), None);
    }

    #[test]
    fn scripted_turns_follow_the_recorded_numbers() {
        // Brick 1 took turns 1 and 3, brick 2 turn 2.
        let s = SharedAgent::scripted(agent(), vec![vec![1, 3], vec![2]]);
        let ms = Duration::from_millis;
        let seats = [SeatState::Waiting(ms(250)), SeatState::Waiting(ms(0))];
        assert_eq!(
            next(&s, &seats),
            Some(0),
            "turn 1 is brick 1's, though brick 2 wakes first"
        );
        assert_eq!(s.changed(0), 1);
        assert_eq!(next(&s, &seats), Some(1));
        assert_eq!(s.changed(1), 2);
        assert_eq!(
            next(&s, &seats),
            Some(1),
            "brick 2 has no more: clock order"
        );
        assert_eq!(s.changed(0), 3);
        assert!(s.lock().script.is_some(), "no divergence");
    }

    #[test]
    fn unordered_turns_go_to_whoever_asks_earliest_deadline_first() {
        let s = SharedAgent::new(agent(), 3, false);
        let ms = Duration::from_millis;
        let seats = [
            SeatState::Starting,
            SeatState::Waiting(ms(9000)),
            SeatState::Away,
        ];
        assert_eq!(next(&s, &seats), Some(1));
        // A seat between turns is not asking: it holds nobody up.
        let seats = [
            SeatState::Away,
            SeatState::Waiting(ms(500)),
            SeatState::Waiting(ms(250)),
        ];
        assert_eq!(next(&s, &seats), Some(2));
    }
}
