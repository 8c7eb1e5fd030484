//! The ranges of the flags' durations and counts, and the value parsers clap has no builder
//! for: every duration and count taken from a flag has a documented range, checked when the
//! command line is parsed, so nothing later can overflow (`Instant + Duration`, a doubling
//! backoff) or wait without bound. Whole numbers are checked by clap's own
//! `value_parser!(u64).range(..)` with the bounds here; durations, seconds, `--fault` and
//! "at least 1" by the parsers below. The messages name the range.

use std::time::Duration;

use nxt_learn::sim::link_model::Fault;

/// `--timeout`: how long to wait for one reply.
pub const TIMEOUT: (Duration, Duration) = nxt_learn::link::TIMEOUT_RANGE;
/// `--reconnect-backoff`: the first wait; doubled at most [`RECONNECT_TRIES_MAX`] times.
pub const BACKOFF: (Duration, Duration) = (Duration::ZERO, Duration::from_secs(60));
/// `--reconnect-tries`: 60 s doubled 16 times is 45 days, far from any overflow.
pub const RECONNECT_TRIES_MAX: i64 = 16;
/// `--steps` (the task files' `steps` has the same range).
pub const STEPS: (u64, u64) = (1, nxt_learn::task::MAX_STEPS);

/// `--steps`: a whole number in [`STEPS`], checked by clap.
pub fn steps() -> clap::builder::RangedU64ValueParser<u64> {
    clap::value_parser!(u64).range(STEPS.0..=STEPS.1)
}
/// `virtual-brick --exit-after`, in seconds: up to 30 days.
pub const EXIT_AFTER_S: (f64, f64) = (0.0, 30.0 * 24.0 * 3600.0);
/// `--battery-floor-mv`: up to a fresh pack's 9 V (an NXT's six AA cells).
pub const BATTERY_FLOOR_MV_MAX: i64 = 9000;
/// `--stuck-steps`: up to 100000 steps (seven hours at 250 ms).
pub const STUCK_STEPS_MAX: i64 = 100_000;
/// A fault's delay or disconnect time, in ms: up to 1 h.
pub const FAULT_MS_MAX: u64 = 3_600_000;

fn show(d: Duration) -> String {
    humantime::format_duration(d).to_string()
}

/// Parse a duration (`500ms`, `2s`) that must lie in `min..=max`.
pub fn duration_in(s: &str, min: Duration, max: Duration) -> Result<Duration, String> {
    let range = format!("{} … {}", show(min), show(max));
    let d = humantime::parse_duration(s)
        .map_err(|e| format!("{e} (expected a duration such as 500ms or 2s, {range})"))?;
    if d < min || d > max {
        return Err(format!("{s} is out of range: expected {range}"));
    }
    Ok(d)
}

/// `--timeout`.
pub fn timeout(s: &str) -> Result<Duration, String> {
    duration_in(s, TIMEOUT.0, TIMEOUT.1)
}

/// `--reconnect-backoff`.
pub fn backoff(s: &str) -> Result<Duration, String> {
    duration_in(s, BACKOFF.0, BACKOFF.1)
}

/// A count that must be at least 1 (`--json-every`). clap's `range(1..)` would name its
/// upper end, u64::MAX, in the message.
pub fn positive(s: &str) -> Result<u64, String> {
    let n: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a whole number (at least 1)"))?;
    if n == 0 {
        return Err("0 is out of range: expected at least 1".to_string());
    }
    Ok(n)
}

/// `virtual-brick --exit-after SECONDS`.
pub fn exit_after(s: &str) -> Result<Duration, String> {
    let (min, max) = EXIT_AFTER_S;
    let range = format!("{min} … {max} seconds (30 days)");
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number of seconds ({range})"))?;
    if !(min..=max).contains(&v) {
        return Err(format!("{s} is out of range: expected {range}"));
    }
    Duration::try_from_secs_f64(v).map_err(|e| format!("{s}: {e} ({range})"))
}

/// `--fault`: the link model's syntax, with exchanges counted from 1 and times bounded.
pub fn fault(s: &str) -> Result<Fault, String> {
    let f: Fault = s.parse()?;
    let exchange = match &f {
        Fault::DropReply { exchange }
        | Fault::Delay { exchange, .. }
        | Fault::Corrupt { exchange, .. } => Some(*exchange),
        Fault::DisconnectAt { .. }
        | Fault::DropBackToBack
        | Fault::BatteryDrain
        | Fault::Stall { .. } => None,
    };
    if exchange == Some(0) {
        return Err(format!(
            "{s}: exchanges are counted from 1 (the first telegram is 1), so @0 never happens"
        ));
    }
    let ms = match &f {
        Fault::Delay { by, .. } => Some(by.as_millis()),
        Fault::DisconnectAt { at, .. } | Fault::Stall { at } => Some(at.as_millis()),
        _ => None,
    };
    if ms.is_some_and(|ms| ms > u128::from(FAULT_MS_MAX)) {
        return Err(format!(
            "{s}: the time is out of range: expected 0 … {FAULT_MS_MAX} ms (1 h)"
        ));
    }
    if let Fault::Corrupt { byte, .. } = &f {
        if *byte > 255 {
            return Err(format!(
                "{s}: byte {byte} is past any reply (a telegram has at most 256 bytes)"
            ));
        }
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_outside_their_range_name_the_range() {
        assert_eq!(timeout("500ms"), Ok(Duration::from_millis(500)));
        let e = timeout("18446744073709551615s").unwrap_err();
        assert!(e.contains("10ms … 1m"), "{e}");
        let e = timeout("0s").unwrap_err();
        assert!(e.contains("out of range"), "{e}");
        assert!(backoff("1000000h").unwrap_err().contains("0s … 1m"));
        assert!(exit_after("1e20").unwrap_err().contains("30 days"));
        assert!(exit_after("NaN").is_err());
        assert_eq!(exit_after("0.3"), Ok(Duration::from_millis(300)));
    }

    #[test]
    fn counts_and_faults() {
        assert!(positive("0").unwrap_err().contains("at least 1"));
        assert!(positive("x").unwrap_err().contains("at least 1"));
        assert_eq!(positive(" 7"), Ok(7));
        assert!(fault("drop-reply@0")
            .unwrap_err()
            .contains("counted from 1"));
        assert!(fault("drop-reply@1").is_ok());
        assert!(fault("disconnect@99999999999").is_err());
        assert!(fault("disconnect@0").is_ok());
    }
}
