//! Run controls: the keyboard when stdin is a terminal, the stop signals always, and whatever
//! else sends them (the dashboard's buttons, the Python environment, a fleet's keys).
//!
//! Keys (thesis appendix A.3 had the same three on the brick's buttons): space pause/resume,
//! `e` exploit-only on/off, `s` save and stop, `q` or Ctrl-C stop. The keyboard is read on its
//! own thread with the terminal in raw mode (crossterm, on every platform); raw mode is undone
//! when [`Controls`] is dropped, which happens on every way out of the run (return, error,
//! unwinding panic).
//!
//! Signals stop a run the same way as `q`, with or without the keyboard (`--no-keys` only
//! turns the keys off): SIGINT, SIGTERM and SIGHUP on Unix (a closed terminal or ssh session
//! is SIGHUP), Ctrl-C, Ctrl-Break and closing the console (also log-off and shut-down) on
//! Windows. The run then commands the motors off and saves at its next step boundary. A second
//! signal while the stop is pending ends the process at once, the default way, for a loop
//! stuck in a long link timeout; so does a signal when no run is going.
//!
//! The handlers are installed once per process and shared by every run in it (library users
//! may run several, one after another or in parallel): a signal stops all runs going at that
//! moment. [`Controls::none`] installs nothing, for in-process tests and benchmarks.
//!
//! Every source but the signals sends into one [`ControlChannel`] per run, each through its
//! own clone of the channel's sender; the signals are atomics, since a Unix handler may touch
//! nothing else, and are read first. The run loop calls [`Controls::poll`] at step boundaries
//! only. Key types: [`Controls`], [`ControlChannel`].

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::Duration;

pub use nxt_core::run::controls::Control;

/// The one channel a run's controls arrive on, whoever sends them: [`ControlChannel::sender`]
/// gives each source its own sender. A clone is the same channel (the receiver sits behind a
/// mutex only so that [`crate::run::RunConfig`] stays `Clone`): give each run a new one.
#[derive(Debug, Clone)]
pub struct ControlChannel {
    tx: Sender<Control>,
    rx: Arc<Mutex<Receiver<Control>>>,
}

impl ControlChannel {
    /// A new, empty channel.
    pub fn new() -> Self {
        let (tx, rx) = mpsc::channel();
        Self {
            tx,
            rx: Arc::new(Mutex::new(rx)),
        }
    }

    /// A sender into this channel, for one more source.
    pub fn sender(&self) -> Sender<Control> {
        self.tx.clone()
    }

    /// The oldest control sent and not yet read. The channel holds a sender itself, so it is
    /// never disconnected.
    fn try_recv(&self) -> Option<Control> {
        // A poisoned lock only means a sender panicked; the queue is still sound.
        let rx = self.rx.lock().unwrap_or_else(|e| e.into_inner());
        rx.try_recv().ok()
    }
}

impl Default for ControlChannel {
    fn default() -> Self {
        Self::new()
    }
}

/// The sources of [`Control`]s for one run.
pub struct Controls {
    channel: ControlChannel,
    /// The process's stop signals, when this run listens to them.
    signals: Option<&'static Signals>,
    signalled: bool,
    stop_thread: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    raw: bool,
}

impl std::fmt::Debug for Controls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controls")
            .field("keyboard", &self.has_keyboard())
            .field("signals", &self.signals.is_some())
            .field("raw", &self.raw)
            .finish()
    }
}

impl Controls {
    /// No keyboard and no signal handlers (in-process tests, benchmarks, a binding that owns
    /// its process's signals): only what is sent into `channel`.
    pub fn none(channel: ControlChannel) -> Self {
        Self {
            channel,
            signals: None,
            signalled: false,
            stop_thread: Arc::new(AtomicBool::new(false)),
            thread: None,
            raw: false,
        }
    }

    /// The stop signals and `channel` always; the keyboard too when `keyboard` is true and
    /// stdin is a terminal.
    pub fn start(keyboard: bool, channel: ControlChannel) -> Self {
        let mut c = Self::none(channel);
        let signals = Signals::get();
        signals.run_started();
        c.signals = Some(signals);
        if keyboard && std::io::stdin().is_terminal() {
            match crossterm::terminal::enable_raw_mode() {
                Ok(()) => {
                    c.raw = true;
                    keep_output_processing();
                    let tx = c.channel.sender();
                    let stop = c.stop_thread.clone();
                    c.thread = std::thread::Builder::new()
                        .name("nxt-learn-keys".into())
                        .spawn(move || read_keys(tx, stop))
                        .ok();
                }
                Err(e) => tracing::warn!("keyboard controls off: cannot enter raw mode ({e})"),
            }
        }
        c
    }

    /// True when the keyboard is being read (the status shows the keys then).
    pub fn has_keyboard(&self) -> bool {
        self.thread.is_some()
    }

    /// The next pending control, if any. A signal reads as [`Control::Stop`].
    pub fn poll(&mut self) -> Option<Control> {
        // The request stays pending (a second signal then terminates); report it once.
        if !self.signalled && self.signals.is_some_and(Signals::stop_requested) {
            self.signalled = true;
            return Some(Control::Stop);
        }
        self.channel.try_recv()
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
        if let Some(s) = self.signals.take() {
            s.run_ended();
        }
    }
}

/// Installed by the first [`Controls::start`].
static SIGNALS: OnceLock<Signals> = OnceLock::new();

/// The process-wide state the signal handlers share with the runs.
///
/// `idle` and `requested` are what the handlers read (only atomics: a Unix handler may do
/// nothing else); the run count is only touched by [`Controls`] on ordinary threads.
struct Signals {
    /// No run is going: a signal acts the default way (ends the process).
    idle: Arc<AtomicBool>,
    /// A stop was asked for during the current runs: the next signal ends the process.
    requested: Arc<AtomicBool>,
    /// Runs with signal controls going now.
    runs: AtomicUsize,
}

impl Signals {
    /// The shared state, installing the handlers on first use.
    fn get() -> &'static Signals {
        SIGNALS.get_or_init(|| {
            let s = Signals {
                idle: Arc::new(AtomicBool::new(true)),
                requested: Arc::new(AtomicBool::new(false)),
                runs: AtomicUsize::new(0),
            };
            s.install();
            s
        })
    }

    fn stop_requested(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }

    fn run_started(&self) {
        if self.runs.fetch_add(1, Ordering::SeqCst) == 0 {
            self.requested.store(false, Ordering::SeqCst);
            self.idle.store(false, Ordering::SeqCst);
        }
    }

    fn run_ended(&self) {
        if self.runs.fetch_sub(1, Ordering::SeqCst) == 1 {
            self.idle.store(true, Ordering::SeqCst);
            self.requested.store(false, Ordering::SeqCst);
        }
    }

    /// SIGINT, SIGTERM, SIGHUP. signal-hook runs a signal's actions in the order they were
    /// registered: "no run: default", then "second signal: default", then "ask for a stop".
    #[cfg(unix)]
    fn install(&self) {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        for sig in [SIGINT, SIGTERM, SIGHUP] {
            let installed = signal_hook::flag::register_conditional_default(sig, self.idle.clone())
                .and_then(|_| {
                    signal_hook::flag::register_conditional_default(sig, self.requested.clone())
                })
                .and_then(|_| signal_hook::flag::register(sig, self.requested.clone()));
            if let Err(e) = installed {
                tracing::warn!(
                    "cannot install the handler for signal {sig} ({e}); it will end a run without saving"
                );
            }
        }
    }

    /// Ctrl-C, Ctrl-Break, console close, log-off and shut-down, through the console control
    /// handler (the C runtime's SIGINT sees only Ctrl-C, and nothing of a closing console).
    #[cfg(windows)]
    fn install(&self) {
        // SAFETY: `console_event` has the signature of a HANDLER_ROUTINE and, being a plain
        // function, lives for the whole process; adding a handler has no other precondition.
        let ok = unsafe {
            windows_sys::Win32::System::Console::SetConsoleCtrlHandler(Some(console_event), 1)
        };
        if ok == 0 {
            tracing::warn!(
                "cannot install the console control handler ({}); Ctrl-C will end a run without saving",
                std::io::Error::last_os_error()
            );
        }
    }

    #[cfg(not(any(unix, windows)))]
    fn install(&self) {
        tracing::warn!("no signal handling on this platform; Ctrl-C will end a run without saving");
    }
}

/// The exit code of a process ended by Ctrl-C on Windows (NTSTATUS 0xC000013A).
#[cfg(windows)]
const STATUS_CONTROL_C_EXIT: i32 = 0xC000_013A_u32 as i32;

/// Windows calls this on a thread of its own for each console event. Returning FALSE passes the
/// event on to the default handler, which ends the process.
#[cfg(windows)]
unsafe extern "system" fn console_event(event: u32) -> windows_sys::Win32::Foundation::BOOL {
    use windows_sys::Win32::System::Console::{CTRL_BREAK_EVENT, CTRL_C_EVENT};
    let Some(s) = SIGNALS.get() else {
        return 0;
    };
    if s.idle.load(Ordering::SeqCst) {
        return 0;
    }
    if s.requested.swap(true, Ordering::SeqCst) {
        // The second: end now, with the code Windows' own Ctrl-C ending gives (not every
        // default handler does; Wine's exits 0, which would read as success).
        std::process::exit(STATUS_CONTROL_C_EXIT);
    }
    if event != CTRL_C_EVENT && event != CTRL_BREAK_EVENT {
        // Close, log-off, shut-down: Windows ends the process once this returns (for a closing
        // console at the latest about 5 s after the event), so wait here for the run to stop
        // and save, within that limit.
        let start = std::time::Instant::now();
        while s.runs.load(Ordering::SeqCst) > 0 && start.elapsed() < Duration::from_millis(4500) {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    1
}

/// Raw input, but cooked output: crossterm's raw mode also turns off output processing, so a
/// bare "\n" (log lines, the status line's end) would not return to the margin on the same
/// terminal. Restored with the rest when raw mode is undone. (On Windows crossterm's raw mode
/// changes only the console's input mode, so there is nothing to do.)
#[cfg(not(unix))]
fn keep_output_processing() {}

/// See above.
#[cfg(unix)]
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

/// The terminal's next key event; `None` once `stop` is raised or the terminal cannot be
/// read. It polls every `every`, so that the thread notices `stop` and raw mode can be undone
/// promptly.
pub(crate) fn next_key(stop: &AtomicBool, every: Duration) -> Option<crossterm::event::KeyEvent> {
    use crossterm::event::{self, Event};
    while !stop.load(Ordering::SeqCst) {
        match event::poll(every) {
            Ok(true) => {}
            Ok(false) => continue,
            Err(_) => return None,
        }
        if let Ok(Event::Key(k)) = event::read() {
            return Some(k);
        }
    }
    None
}

fn read_keys(tx: mpsc::Sender<Control>, stop: Arc<AtomicBool>) {
    use crossterm::event::{KeyCode, KeyEventKind, KeyModifiers};
    let mut ctrl_c_before = false;
    while let Some(k) = next_key(&stop, Duration::from_millis(100)) {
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
    #[cfg(unix)]
    if let Err(e) = signal_hook::low_level::emulate_default_handler(signal_hook::consts::SIGINT) {
        tracing::warn!("cannot end the process on the second Ctrl-C: {e}");
    }
    // What the default console handler does on Ctrl-C: end with STATUS_CONTROL_C_EXIT.
    #[cfg(windows)]
    std::process::exit(STATUS_CONTROL_C_EXIT);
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
        let mut c = Controls::none(ControlChannel::new());
        assert_eq!(c.poll(), None);
    }

    #[test]
    fn every_source_sends_into_the_one_channel_in_order() {
        let channel = ControlChannel::new();
        let (a, b) = (channel.sender(), channel.sender());
        let mut c = Controls::none(channel);
        a.send(Control::TogglePause).unwrap();
        b.send(Control::ToggleExploit).unwrap();
        a.send(Control::Stop).unwrap();
        assert_eq!(c.poll(), Some(Control::TogglePause));
        assert_eq!(c.poll(), Some(Control::ToggleExploit));
        assert_eq!(c.poll(), Some(Control::Stop));
        assert_eq!(c.poll(), None);
        drop((a, b));
        assert_eq!(
            c.poll(),
            None,
            "with every outside sender gone the channel still reads"
        );
    }
}
