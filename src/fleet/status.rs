//! The fleet's status line: every brick's step, its reward average and how it ended, on one
//! line of stderr refreshed once a second while the bricks run (off with `--quiet` and
//! `--json`).

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::run::{RunEvent, RunObserver, RunView};

/// What the line shows of one brick.
#[derive(Debug, Clone, Default)]
struct BrickStatus {
    step: u64,
    total: u64,
    avg_reward: f64,
    ended: Option<&'static str>,
}

/// One brick's view, fed by its run's events.
#[derive(Debug, Clone, Default)]
pub(crate) struct Progress(Arc<Mutex<BrickStatus>>);

impl Progress {
    fn lock(&self) -> std::sync::MutexGuard<'_, BrickStatus> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl RunObserver for Progress {
    fn on_event(
        &mut self,
        ev: &RunEvent,
        run: RunView<'_>,
    ) -> Result<(), crate::run::ObserverError> {
        let mut s = self.lock();
        match ev {
            RunEvent::Step(r) => {
                s.step = r.step + 1;
                s.total = r.total;
                s.avg_reward = r.avg_reward;
            }
            RunEvent::Exit { reason, .. } => {
                s.step = run.step();
                s.ended = Some(match reason {
                    crate::run::ExitReason::Completed => "done",
                    crate::run::ExitReason::Stopped | crate::run::ExitReason::SaveAndStop => {
                        "stopped"
                    }
                    crate::run::ExitReason::LinkLost(_) => "link lost",
                    crate::run::ExitReason::BatteryLow(_) => "battery low",
                    crate::run::ExitReason::Stuck(_) => "stuck",
                    crate::run::ExitReason::BrickFailed(_) => "failed",
                    crate::run::ExitReason::OutputFailed(_) => "cannot write",
                });
            }
            _ => {}
        }
        Ok(())
    }
}

/// The line's thread; the line is finished (a newline) when this is dropped.
#[derive(Debug)]
pub(crate) struct StatusLine {
    /// Held, never read: dropping it stops the thread, which then finishes the line.
    _painter: super::Worker,
}

impl StatusLine {
    /// Show `bricks` (name, progress) until dropped.
    pub(crate) fn start(bricks: Vec<(String, Progress)>) -> Self {
        let painter = super::Worker::spawn("nxt-learn-fleet-status", move |flag| {
            let mut shown = false;
            while !flag.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(200));
                let text = line(&bricks);
                eprint!("\r{text}\x1b[K");
                shown = true;
                for _ in 0..4 {
                    if flag.load(Ordering::SeqCst) {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
            if shown {
                eprint!("\r{}\x1b[K\r\n", line(&bricks));
            }
        });
        Self { _painter: painter }
    }
}

/// `sim 40/200 r 0.41 | usb-0016… 41/200 r 0.38 | bt-rfcomm1 17/200 link lost`.
fn line(bricks: &[(String, Progress)]) -> String {
    bricks
        .iter()
        .map(|(name, p)| {
            let s = p.lock().clone();
            match s.ended {
                Some(e) => format!("{name} {}/{} {e}", s.step, s.total),
                None => format!("{name} {}/{} r {:.2}", s.step, s.total, s.avg_reward),
            }
        })
        .collect::<Vec<_>>()
        .join(" | ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_names_every_brick_and_how_it_ended() {
        let (a, b) = (Progress::default(), Progress::default());
        *a.lock() = BrickStatus {
            step: 40,
            total: 200,
            avg_reward: 0.412,
            ended: None,
        };
        *b.lock() = BrickStatus {
            step: 17,
            total: 200,
            avg_reward: 0.1,
            ended: Some("link lost"),
        };
        assert_eq!(
            line(&[("sim".into(), a), ("bt-rfcomm1".into(), b)]),
            "sim 40/200 r 0.41 | bt-rfcomm1 17/200 link lost"
        );
    }
}
