//! Transcendental functions that give the same bits on every platform.
//!
//! `f64::sin` and friends call the platform's libm, and those differ in the last bits (glibc's
//! against mingw's, for one): a seeded run of the virtual brick then drifted by 1e-3 cm over
//! 2000 steps under Wine, enough for one contact to be decided the other way and for the
//! Windows build to learn a different Q-table from the same seed. These are the `libm` crate's
//! (a port of musl's libm), the same code everywhere. Square roots need nothing: IEEE 754
//! rounds them exactly on every platform.

/// `x.sin()`, the same on every platform.
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}

/// `x.cos()`, the same on every platform.
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// `x.sin_cos()`, the same on every platform.
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

/// `x.ln()`, the same on every platform.
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}

/// `x.exp()`, the same on every platform.
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// `x.powf(y)`, the same on every platform.
pub fn powf(x: f64, y: f64) -> f64 {
    libm::pow(x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agrees_with_the_platform_to_the_last_bits_or_so() {
        for i in -100..=100 {
            let x = f64::from(i) * 0.37;
            assert!((sin(x) - x.sin()).abs() <= 1e-15, "sin {x}");
            assert!((cos(x) - x.cos()).abs() <= 1e-15, "cos {x}");
            let (s, c) = sin_cos(x);
            assert_eq!((s, c), (sin(x), cos(x)), "sin_cos {x}");
            assert!(
                (exp(x / 10.0) / (x / 10.0).exp() - 1.0).abs() <= 1e-15,
                "exp {x}"
            );
        }
        assert_eq!(powf(2.0, 10.0), 1024.0);
    }
}
