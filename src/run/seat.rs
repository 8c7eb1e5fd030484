//! The place of one agent shared by the runs of a fleet, and each run's seat at it: whose
//! turn it is, in order on virtual clocks or as deadlines come on wall clocks, and what each
//! turn changed ([`super::shared`] runs a seated loop in those turns).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use nxt_core::learn::Agent;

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
    pub(super) ordered: bool,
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
    pub(super) fn take_turn(&self, index: usize, at: Duration) {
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
    pub(super) fn end_turn(&self, index: usize, at: Duration) {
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
    pub(super) fn changed(&self, index: usize) -> u64 {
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

    /// Run `f` on the shared agent (only by the running seat).
    pub(super) fn with_agent<R>(&self, f: impl FnOnce(&mut Agent) -> R) -> R {
        f(&mut self.lock().agent)
    }
}

/// One run's place at a [`SharedAgent`] (set as [`super::RunConfig::seat`]).
#[derive(Debug, Clone)]
pub struct Seat {
    pub(super) shared: Arc<SharedAgent>,
    pub(super) index: usize,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn agent() -> Agent {
        let params = nxt_core::task::Task::load("wander1")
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
