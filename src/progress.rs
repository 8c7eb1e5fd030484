//! Progress bars for the long commands (sweep, collect, the real-time benchmark), on stderr
//! and only where a person watches: hidden when stderr is not a terminal or `--json` asked
//! for machine output, so logs and pipes get no control characters.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `total` `unit`s (`"experiments"`, `"steps"`), hidden when `quiet` or when
/// stderr is not a terminal.
pub fn bar(total: u64, quiet: bool, unit: &str) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    let template = format!("{{bar:40}} {{pos}}/{{len}} {unit} ({{eta}} left)");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        bar.set_style(style);
    }
    bar
}
