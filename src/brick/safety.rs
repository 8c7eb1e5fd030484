//! The safety tacho limit: each drive command carries a limit so that a host that goes silent
//! leaves the robot coasting to a stop within about a second, while a fresh command every step
//! keeps the wheels turning without a hiccup.
//!
//! Why a host-side model of the brick's target: the firmware adds a new limit to the *previous
//! target* (reference Part II §3.2, FW `dOutputSetTachoLimit`), not to the current count. Sending
//! the same limit every step would push the target further ahead each step (it grows by the
//! limit while the wheel moves less than that), so after a minute of driving a silent host
//! would leave the robot running for a long time. Resetting the count (UPDATERESETCOUNT) each
//! step is no cure: it also zeroes the target and stops the motor. So we track the target as
//! the firmware does and choose each limit to put the new target `margin` degrees ahead of the
//! last observed count.
//!
//! The model: after `Brick::setup` resets the counts (motors stopped), target = count = 0. A
//! drive with power p ≠ 0 and limit L moves the target by +L (p > 0) or −L (p < 0). Coast,
//! brake and power-0 commands carry limit 0 (run forever), which leaves the target where it is
//! (with speed 0 the firmware does not track the count). Key type: [`TachoGuard`].

/// Host-side mirror of one motor's tacho target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct TachoGuard {
    target: i64,
}

impl TachoGuard {
    /// A guard for a motor whose count and target were just reset to 0.
    pub(crate) fn reset() -> Self {
        Self { target: 0 }
    }

    /// A guard that assumes the target sits at `count` (used when the firmware cannot reset).
    pub(crate) fn at(count: i32) -> Self {
        Self {
            target: count as i64,
        }
    }

    /// The modelled target.
    pub(crate) fn target(&self) -> i64 {
        self.target
    }

    /// The limit to send with `power` so that the new target lies `margin` degrees past
    /// `count` in the direction of travel, and record the move. Returns 0 (run forever, target
    /// unchanged) for power 0. Never returns 0 for a moving command: 0 would mean "no limit".
    pub(crate) fn limit_for(&mut self, power: i8, count: i32, margin: u32) -> u32 {
        let count = count as i64;
        let margin = margin.max(1) as i64;
        let limit = match power.signum() {
            0 => return 0,
            1 => count + margin - self.target,
            _ => self.target - (count - margin),
        };
        let limit = limit.clamp(1, u32::MAX as i64);
        if power > 0 {
            self.target += limit;
        } else {
            self.target -= limit;
        }
        limit as u32
    }
}

/// The margin for `power`: `full_power_margin` degrees at |power| 100, scaled linearly, at
/// least `min` degrees.
pub(crate) fn margin_for(power: i8, full_power_margin: u32, min: u32) -> u32 {
    let scaled = full_power_margin as u64 * power.unsigned_abs() as u64 / 100;
    (scaled as u32).max(min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_stays_a_margin_ahead_while_driving() {
        let mut g = TachoGuard::reset();
        let mut count = 0;
        for _ in 0..1000 {
            let l = g.limit_for(75, count, 262);
            assert!(l >= 1);
            assert_eq!(g.target(), count as i64 + 262);
            count += 130; // the wheel moves about half the margin per step
        }
    }

    #[test]
    fn reversing_puts_the_target_behind() {
        let mut g = TachoGuard::reset();
        g.limit_for(50, 0, 100);
        assert_eq!(g.target(), 100);
        let l = g.limit_for(-50, 80, 100);
        assert_eq!(l, 120);
        assert_eq!(g.target(), -20);
    }

    #[test]
    fn overshoot_past_the_target_is_absorbed() {
        let mut g = TachoGuard::reset();
        g.limit_for(100, 0, 350);
        // The host went silent; the wheel coasted 40 degrees past the target.
        let l = g.limit_for(100, 390, 350);
        assert_eq!(l, 390);
        assert_eq!(g.target(), 740);
    }

    #[test]
    fn a_stalled_wheel_still_gets_a_real_limit() {
        let mut g = TachoGuard::reset();
        g.limit_for(60, 0, 200);
        assert_eq!(g.limit_for(60, 0, 200), 1);
        assert_eq!(g.limit_for(0, 0, 200), 0);
        assert_eq!(g.target(), 201);
    }

    #[test]
    fn margin_scales_with_power() {
        assert_eq!(margin_for(100, 350, 20), 350);
        assert_eq!(margin_for(-50, 350, 20), 175);
        assert_eq!(margin_for(1, 350, 20), 20);
    }
}
