//! NXT fixed-point emulation of the Q update: the NXC line of thesis Fig 4.1 / eq. 4.3,
//!
//! ```text
//! Q[s][a] = ((FP-alpha)*Q[s][a])/FP + (alpha*(R+(GAMMA*V[sp])/FP))/FP;
//! ```
//!
//! with every value an `i32` already multiplied by FP, C's truncating division, and the brick's
//! 32-bit two's-complement wrap-around on overflow. Each wrapped operation is counted, so a run
//! can report how often the robot would have computed garbage (thesis §4.2.1).

/// Convert a real number to fixed point (`round(x · FP)`, saturating at the i32 range).
pub fn to_fixed(x: f64, fp: i32) -> i32 {
    // `as` saturates and maps NaN to 0, which is what we want for out-of-range inputs.
    (x * f64::from(fp)).round() as i32
}

/// Convert a fixed-point value back to a real number.
pub fn from_fixed(x: i32, fp: i32) -> f64 {
    f64::from(x) / f64::from(fp)
}

/// Multiply with 32-bit wrap-around, counting an overflow.
fn mul(a: i32, b: i32, overflows: &mut u64) -> i32 {
    let (r, o) = a.overflowing_mul(b);
    *overflows += u64::from(o);
    r
}

/// Add with 32-bit wrap-around, counting an overflow.
fn add(a: i32, b: i32, overflows: &mut u64) -> i32 {
    let (r, o) = a.overflowing_add(b);
    *overflows += u64::from(o);
    r
}

/// Truncating division as in C; `fp > 0`, so only `i32::MIN / -1` could wrap, and cannot occur.
fn div(a: i32, fp: i32) -> i32 {
    a.wrapping_div(fp)
}

/// One fixed-point update. All arguments are already scaled by `fp`; `target` is V(s′) for
/// Q-learning or Q(s′, a′) for SARSA. Returns the new Q(s, a).
pub fn update(
    q: i32,
    alpha: i32,
    gamma: i32,
    reward: i32,
    target: i32,
    fp: i32,
    overflows: &mut u64,
) -> i32 {
    let keep = div(mul(fp.wrapping_sub(alpha), q, overflows), fp);
    let discounted = div(mul(gamma, target, overflows), fp);
    let learned = div(
        mul(alpha, add(reward, discounted, overflows), overflows),
        fp,
    );
    add(keep, learned, overflows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_update_matches_hand_computation() {
        let mut o = 0;
        // α 0.02, γ 0.9, R = 1, Q = V = 0 at FP 10000: (200 * (10000 + 0)) / 10000 = 200.
        assert_eq!(update(0, 200, 9000, 10000, 0, 10000, &mut o), 200);
        // Second step, Q = 200, V = 200: (9800*200)/10000 = 196; (9000*200)/10000 = 180;
        // (200*(10000+180))/10000 = 203 (203.6 truncated).
        assert_eq!(update(200, 200, 9000, 10000, 200, 10000, &mut o), 399);
        assert_eq!(o, 0);
    }

    #[test]
    fn division_truncates_toward_zero_like_c() {
        let mut o = 0;
        // R = -0.2: (200 * -2000) / 10000 = -40 exactly; with Q = -41: (9800 * -41) / 10000 =
        // -40.18 → -40 (toward zero, not -41).
        assert_eq!(update(-41, 200, 9000, -2000, 0, 10000, &mut o), -80);
    }

    #[test]
    fn large_values_wrap_and_are_counted() {
        let mut o = 0;
        // FP 100000 with Q at 10 (1e6 scaled): 98000 * 1e6 overflows i32.
        let q = update(1_000_000, 2000, 90000, 100_000, 1_000_000, 100_000, &mut o);
        assert!(o >= 1);
        let mut wrapped = 0;
        let expected = 98_000i32.wrapping_mul(1_000_000) / 100_000;
        assert_eq!(
            q.wrapping_sub(expected),
            update(0, 2000, 90000, 100_000, 1_000_000, 100_000, &mut wrapped)
        );
    }

    #[test]
    fn conversion_rounds() {
        assert_eq!(to_fixed(-0.7, 10000), -7000);
        assert_eq!(to_fixed(0.1, 10000), 1000);
        assert_eq!(from_fixed(2500, 10000), 0.25);
    }
}
