//! The keyboard of a fleet: the run keys (space pause/resume, `e` exploit on/off, `s` save and
//! stop, `q` stop) act on the selected bricks; `1` … `9` select one brick by its number (its
//! place in `fleet.json`), `a` all of them (the default). Ctrl-C stops every brick (in raw mode
//! it is a key, not a signal).
//!
//! Read on its own thread with the terminal in raw mode (crossterm), like one run's keys;
//! each control goes to the chosen bricks' control queues, which their loops read at step
//! boundaries as they read the dashboard's buttons.

use std::io::IsTerminal;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::Duration;

use crate::run::controls::Control;

/// Which bricks the run keys act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Selection {
    /// Every brick.
    All,
    /// One brick, by 0-based index.
    One(usize),
}

/// What a key does with `n` bricks: a new selection, or controls for some bricks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum KeyEffect {
    /// The selection changed.
    Select(Selection),
    /// Send this control to these bricks.
    Send(Control, Vec<usize>),
    /// Nothing.
    None,
}

/// The effect of key `c` (`ctrl_c`: it was Ctrl-C) with `sel` selected among `n` bricks.
pub(crate) fn effect(c: char, ctrl_c: bool, sel: Selection, n: usize) -> KeyEffect {
    let chosen = match sel {
        Selection::All => (0..n).collect(),
        Selection::One(i) => vec![i],
    };
    if ctrl_c {
        return KeyEffect::Send(Control::Stop, (0..n).collect());
    }
    match c {
        'a' | 'A' => KeyEffect::Select(Selection::All),
        '1'..='9' => {
            let i = c as usize - '1' as usize;
            if i < n {
                KeyEffect::Select(Selection::One(i))
            } else {
                KeyEffect::None
            }
        }
        ' ' => KeyEffect::Send(Control::TogglePause, chosen),
        'e' | 'E' => KeyEffect::Send(Control::ToggleExploit, chosen),
        's' | 'S' => KeyEffect::Send(Control::SaveAndStop, chosen),
        'q' | 'Q' => KeyEffect::Send(Control::Stop, chosen),
        _ => KeyEffect::None,
    }
}

/// The fleet's keyboard while it runs; the terminal leaves raw mode when this is dropped.
#[derive(Debug)]
pub(crate) struct FleetKeys {
    reader: super::Worker,
}

impl FleetKeys {
    /// Read the keys for the bricks `names`, sending to `queues` (one per brick); `None` when
    /// stdin is not a terminal or raw mode cannot be had.
    pub(crate) fn start(names: Vec<String>, queues: Vec<Sender<Control>>) -> Option<Self> {
        if !std::io::stdin().is_terminal() {
            return None;
        }
        if let Err(e) = crossterm::terminal::enable_raw_mode() {
            tracing::warn!("keyboard controls off: cannot enter raw mode ({e})");
            return None;
        }
        let list: Vec<String> = names
            .iter()
            .enumerate()
            .take(9)
            .map(|(i, n)| format!("{} {n}", i + 1))
            .collect();
        say(&format!(
            "keys: 1-9 pick a brick ({}), a all; then space pause/resume, e exploit on/off, s save and stop, q stop",
            list.join(", ")
        ));
        let reader = super::Worker::spawn("nxt-learn-fleet-keys", move |stop| {
            read(names, queues, stop)
        });
        Some(Self { reader })
    }
}

impl Drop for FleetKeys {
    fn drop(&mut self) {
        // The reader is done with the terminal before it leaves raw mode.
        self.reader.stop();
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

/// A line on stderr that reads right in raw mode.
fn say(text: &str) {
    use std::io::Write as _;
    let _ = write!(std::io::stderr(), "{text}\r\n");
}

fn read(names: Vec<String>, queues: Vec<Sender<Control>>, stop: Arc<AtomicBool>) {
    use crossterm::event::{KeyCode, KeyEventKind, KeyModifiers};
    let mut sel = Selection::All;
    while let Some(k) = crate::run::controls::next_key(&stop, Duration::from_millis(50)) {
        if k.kind != KeyEventKind::Press {
            continue;
        }
        let KeyCode::Char(c) = k.code else {
            continue;
        };
        let ctrl_c = k.modifiers.contains(KeyModifiers::CONTROL) && c == 'c';
        match effect(c, ctrl_c, sel, queues.len()) {
            KeyEffect::Select(s) => {
                sel = s;
                match s {
                    Selection::All => say("keys act on every brick"),
                    Selection::One(i) => say(&format!(
                        "keys act on brick {} ({})",
                        i + 1,
                        names.get(i).map_or("?", String::as_str)
                    )),
                }
            }
            KeyEffect::Send(control, bricks) => {
                for i in bricks {
                    if let Some(q) = queues.get(i) {
                        // A brick whose run has ended no longer reads its queue.
                        let _ = q.send(control);
                    }
                }
            }
            KeyEffect::None => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_pick_a_brick_or_all_and_act_on_the_pick() {
        let n = 3;
        assert_eq!(
            effect('2', false, Selection::All, n),
            KeyEffect::Select(Selection::One(1))
        );
        assert_eq!(effect('4', false, Selection::All, n), KeyEffect::None);
        assert_eq!(
            effect(' ', false, Selection::One(1), n),
            KeyEffect::Send(Control::TogglePause, vec![1])
        );
        assert_eq!(
            effect('q', false, Selection::All, n),
            KeyEffect::Send(Control::Stop, vec![0, 1, 2])
        );
        assert_eq!(
            effect('c', true, Selection::One(0), n),
            KeyEffect::Send(Control::Stop, vec![0, 1, 2])
        );
        assert_eq!(
            effect('a', false, Selection::One(2), n),
            KeyEffect::Select(Selection::All)
        );
    }
}
