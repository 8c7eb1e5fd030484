//! READ IO MAP / WRITE IO MAP and FIND FIRST/NEXT MODULE over the firmware's module table
//! (FW `c_loader.c` `cLoaderGetIoMapInfo`/`cLoaderFindModule`, `c_comm.c`; Part II §1–§2).
//!
//! Owns the module table (IDs, names, IO-map sizes, scheduler order) and the byte views: the
//! Output, Input, LowSpeed and UI maps are the emulated modules' real state, the Command map
//! carries the tick counter, and the other modules read as zeros and forget writes (nothing
//! here emulates them). Key function: [`matches`].

// The module table (IDs, FIND names, IO-map sizes, scheduler order) is the protocol crate's:
// host and brick read the same one.
pub use nxt_protocol::iomap::{module, ModuleInfo, COMMAND, INPUT, LOWSPEED, MODULES, OUTPUT, UI};

/// The loader's pattern match: `*` matches any run of characters, comparison ignores case.
pub fn matches(pattern: &str, name: &str) -> bool {
    fn go(p: &[u8], n: &[u8]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((b'*', rest)) => (0..=n.len()).any(|i| go(rest, &n[i..])),
            Some((c, rest)) => n
                .split_first()
                .is_some_and(|(d, nrest)| c.eq_ignore_ascii_case(d) && go(rest, nrest)),
        }
    }
    go(pattern.as_bytes(), name.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_match_like_the_loader() {
        assert!(matches("*.*", "Output.mod"));
        assert!(matches("*.mod", "Low Speed.mod"));
        assert!(matches("output.mod", "Output.mod"));
        assert!(matches("Out*", "Output.mod"));
        assert!(!matches("Input.mod", "Output.mod"));
        assert!(!matches("", "Output.mod"));
    }

    #[test]
    fn table_sizes_match_the_reference() {
        assert_eq!(module(OUTPUT).map(|m| m.iomap_size), Some(100));
        assert_eq!(module(INPUT).map(|m| m.iomap_size), Some(416));
        assert_eq!(module(LOWSPEED).map(|m| m.iomap_size), Some(167));
        assert_eq!(module(UI).map(|m| m.iomap_size), Some(40));
        assert_eq!(module(0x1234), None);
    }
}
