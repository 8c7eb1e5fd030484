//! Run controls: the keyboard when stdin is a terminal, signals otherwise.
//!
//! Keys (thesis appendix A.3 had the same three on the brick's buttons): space pause/resume,
//! `e` exploit-only on/off, `s` save and stop, `q` or Ctrl-C stop. The keyboard is read on its
//! own thread with the terminal in raw mode; raw mode is undone when [`Controls`] is dropped,
//! which happens on every way out of the run (return, error, unwinding panic). SIGINT and
//! SIGTERM set a flag (signal-hook) in both modes; a second Ctrl-C while stopping terminates
//! the process the default way, for a loop stuck in a long link timeout.
//!
//! The run loop calls [`Controls::poll`] at step boundaries only. Key type: [`Controls`].

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// What the person asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Toggle pause (motors off while paused).
    TogglePause,
    /// Toggle exploit-only (no learning, greedy actions).
    ToggleExploit,
    /// Save and stop (the run counts as finished).
    SaveAndStop,
    /// Stop (saved too; resumable).
    Stop,
}

/// The sources of [`Control`]s for one run.
pub struct Controls {
    keys: Option<Receiver<Control>>,
    signal: Arc<AtomicBool>,
    signalled: bool,
    stop_thread: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    raw: bool,
}

impl std::fmt::Debug for Controls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controls")
            .field("keyboard", &self.keys.is_some())
            .field("raw", &self.raw)
            .finish()
    }
}

impl Controls {
    /// No controls at all (library use, tests, benchmarks).
    pub fn none() -> Self {
        Self {
            keys: None,
            signal: Arc::new(AtomicBool::new(false)),
            signalled: false,
            stop_thread: Arc::new(AtomicBool::new(false)),
            thread: None,
            raw: false,
        }
    }

    /// Signals always; the keyboard too when stdin is a terminal and `keyboard` is true.
    pub fn start(keyboard: bool) -> Self {
        let mut c = Self::none();
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // The conditional default makes a second signal kill the process outright.
            let _ = signal_hook::flag::register_conditional_default(sig, c.signal.clone());
            if let Err(e) = signal_hook::flag::register(sig, c.signal.clone()) {
                tracing::warn!(
                    "cannot install the signal handler ({e}); Ctrl-C will not save the run"
                );
            }
        }
        if keyboard && std::io::stdin().is_terminal() {
            match crossterm::terminal::enable_raw_mode() {
                Ok(()) => {
                    c.raw = true;
                    keep_output_processing();
                    let (tx, rx) = mpsc::channel();
                    let stop = c.stop_thread.clone();
                    c.thread = std::thread::Builder::new()
                        .name("nxt-learn-keys".into())
                        .spawn(move || read_keys(tx, stop))
                        .ok();
                    c.keys = Some(rx);
                }
                Err(e) => tracing::warn!("keyboard controls off: cannot enter raw mode ({e})"),
            }
        }
        c
    }

    /// True when the keyboard is being read (the status shows the keys then).
    pub fn has_keyboard(&self) -> bool {
        self.keys.is_some()
    }

    /// The next pending control, if any. A signal reads as [`Control::Stop`].
    pub fn poll(&mut self) -> Option<Control> {
        // The flag stays set (a second signal then terminates); report it once.
        if self.signal.load(Ordering::SeqCst) && !self.signalled {
            self.signalled = true;
            return Some(Control::Stop);
        }
        let rx = self.keys.as_ref()?;
        match rx.try_recv() {
            Ok(c) => Some(c),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => {
                self.keys = None;
                None
            }
        }
    }
}

impl Drop for Controls {
    fn drop(&mut self) {
        self.stop_thread.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if self.raw {
            let _ = crossterm::terminal::disable_raw_mode();
        }
    }
}

/// Raw input, but cooked output: crossterm's raw mode also turns off output processing, so a
/// bare "\n" (log lines, the status line's end) would not return to the margin on the same
/// terminal. Restored with the rest when raw mode is undone.
fn keep_output_processing() {
    use nix::sys::termios::{tcgetattr, tcsetattr, OutputFlags, SetArg};
    let stdin = std::io::stdin();
    match tcgetattr(&stdin) {
        Ok(mut t) => {
            t.output_flags |= OutputFlags::OPOST | OutputFlags::ONLCR;
            if let Err(e) = tcsetattr(&stdin, SetArg::TCSANOW, &t) {
                tracing::debug!("cannot keep output processing in raw mode: {e}");
            }
        }
        Err(e) => tracing::debug!("cannot read the terminal settings: {e}"),
    }
}

/// Map a key to a control.
pub fn key_control(code: crossterm::event::KeyCode, ctrl: bool) -> Option<Control> {
    use crossterm::event::KeyCode;
    match code {
        KeyCode::Char('c') if ctrl => Some(Control::Stop),
        KeyCode::Char(' ') => Some(Control::TogglePause),
        KeyCode::Char('e') | KeyCode::Char('E') => Some(Control::ToggleExploit),
        KeyCode::Char('s') | KeyCode::Char('S') => Some(Control::SaveAndStop),
        KeyCode::Char('q') | KeyCode::Char('Q') | KeyCode::Esc => Some(Control::Stop),
        _ => None,
    }
}

fn read_keys(tx: mpsc::Sender<Control>, stop: Arc<AtomicBool>) {
    use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    let mut ctrl_c_before = false;
    while !stop.load(Ordering::SeqCst) {
        // Poll with a timeout so the thread notices `stop` and raw mode can be undone promptly.
        match event::poll(Duration::from_millis(100)) {
            Ok(true) => {}
            Ok(false) => continue,
            Err(_) => return,
        }
        let Ok(Event::Key(k)) = event::read() else {
            continue;
        };
        if k.kind == KeyEventKind::Release {
            continue;
        }
        let ctrl = k.modifiers.contains(KeyModifiers::CONTROL);
        if ctrl && k.code == KeyCode::Char('c') {
            if ctrl_c_before {
                second_ctrl_c();
            }
            ctrl_c_before = true;
        }
        if let Some(c) = key_control(k.code, ctrl) {
            if tx.send(c).is_err() {
                return;
            }
        }
    }
}

/// In raw mode Ctrl-C is a key, not SIGINT, and the loop reads keys only at step boundaries; so
/// a second Ctrl-C does here what a second SIGINT does (the loop may be stuck in a long link
/// timeout or reconnection): give the terminal back, then end the process the default way.
fn second_ctrl_c() {
    let _ = crossterm::terminal::disable_raw_mode();
    if let Err(e) = signal_hook::low_level::emulate_default_handler(signal_hook::consts::SIGINT) {
        tracing::warn!("cannot end the process on the second Ctrl-C: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossterm::event::KeyCode;

    #[test]
    fn keys_map_to_controls() {
        assert_eq!(
            key_control(KeyCode::Char(' '), false),
            Some(Control::TogglePause)
        );
        assert_eq!(
            key_control(KeyCode::Char('e'), false),
            Some(Control::ToggleExploit)
        );
        assert_eq!(
            key_control(KeyCode::Char('s'), false),
            Some(Control::SaveAndStop)
        );
        assert_eq!(key_control(KeyCode::Char('q'), false), Some(Control::Stop));
        assert_eq!(key_control(KeyCode::Char('c'), true), Some(Control::Stop));
        assert_eq!(key_control(KeyCode::Char('c'), false), None);
        assert_eq!(key_control(KeyCode::Char('x'), false), None);
    }

    #[test]
    fn no_controls_never_fire() {
        let mut c = Controls::none();
        assert_eq!(c.poll(), None);
    }
}
