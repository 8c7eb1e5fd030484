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
//! byte. On wall clocks a run takes its turn when its deadline comes (arrival order), and a
//! step's observation goes without one: it only reads the sensors, and over Bluetooth it
//! takes 100–150 ms that would otherwise hold every other brick's turn (and its schedule).
//! Either way each turn that changed the agent records a `shared` event (`agent step N`, the
//! agent's update count after it) in that brick's trace, so the order of the updates is on
//! record. A run's way out (stopping the motors, writing its files) needs no agent and goes
//! after the seat is left, so it holds no other brick's turn.

use std::time::{Duration, Instant};

use super::driver::{Driver, SliceEnd};
pub(crate) use super::seat::{Seat, SharedAgent};
use super::types::{RunError, RunSummary};
use crate::trace::TraceEvent;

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
    let (way_out, last_turn) = loop {
        let at = wake.unwrap_or_else(|| driver.now());
        // Woken already: by an observation that led anywhere but to its boundary (a failed
        // read, a reconnection), which goes on in the turn from where the machine is.
        let mut woken = false;
        if !shared.ordered && wake.is_some() && driver.machine.awaits_observation() {
            if let Some(boundary) = observe_alone(&mut driver, at) {
                wake = Some(boundary);
                continue;
            }
            woken = true;
        }
        if !shared.ordered && !woken {
            // On a wall clock the deadline comes first, then the turn: arrival order.
            driver.sleep_until(at);
        }
        shared.take_turn(index, at);
        shared.with_agent(|a| driver.machine.swap_agent(a));
        // Compared whole: acting draws from the agent's RNG without learning anything.
        let before = driver.machine.agent().clone();
        if wake.is_some() && !woken {
            driver.wake_at(at);
        }
        let next = driver.slice();
        let turn = (driver.machine.agent() != &before).then(|| {
            let turn = shared.changed(index);
            format!("agent step {}, turn {turn}", driver.machine.agent().steps())
        });
        match next {
            SliceEnd::Wait(t) => {
                if let Some(detail) = turn {
                    driver.trace_event(TraceEvent::Shared, &detail);
                }
                shared.with_agent(|a| driver.machine.swap_agent(a));
                shared.end_turn(index, t);
                wake = Some(t);
            }
            SliceEnd::Leaving(a) => break (Some(a), turn),
            SliceEnd::Done => break (None, turn),
        }
    };
    // Still this seat's turn: the run's outputs are written from the shared agent as it is
    // now, and the fleet keeps the agent itself (the machine's end work goes to a copy).
    let mut copy = driver.machine.agent().clone();
    shared.with_agent(|a| driver.machine.swap_agent(a));
    driver.machine.swap_agent(&mut copy);
    // The seat is left before the motors are stopped and the files written: the motors-off
    // command is link time (two exchanges, 7 ms over USB), and the files (q.json, the
    // summary, the last checkpoint) took tens of milliseconds; either held the other
    // bricks' turns.
    shared.leave(index);
    if let Some(a) = way_out {
        driver.run_out(a);
    }
    // The last turn's event follows the stop in the trace, as it always has: the fleet page
    // takes the turn after a brick's stop as that brick's last.
    if let Some(detail) = last_turn {
        driver.trace_event(TraceEvent::Shared, &detail);
    }
    driver.finish(battery_mv, started_utc, wall)
}

/// Wake at `at` and take the step's observation without the agent; its boundary, or `None`
/// when the machine went anywhere else than to wait for it (the rest then needs the turn).
/// Events wait for the next turn's slice, which delivers them first, in order.
fn observe_alone(driver: &mut Driver<'_>, at: Duration) -> Option<Duration> {
    driver.wake_at(at);
    let action = driver.machine.poll_action()?;
    driver.perform(action);
    if driver.machine.awaits_boundary() {
        driver.machine.poll_timeout()
    } else {
        None
    }
}
