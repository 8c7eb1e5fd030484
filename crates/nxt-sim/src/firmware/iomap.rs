//! READ IO MAP / WRITE IO MAP and FIND FIRST/NEXT MODULE over the firmware's module table
//! (FW `c_loader.c` `cLoaderGetIoMapInfo`/`cLoaderFindModule`, `c_comm.c`; Part II §1–§2).
//!
//! Owns the module table (IDs, names, IO-map sizes, scheduler order) and the byte views: the
//! Output, Input, LowSpeed and UI maps are the emulated modules' real state, the Command map
//! carries the tick counter, and the other modules read as zeros and forget writes (nothing
//! here emulates them). Key type: [`Module`].

/// One entry of the module table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Module {
    /// The module ID on the wire.
    pub id: u32,
    /// The name FIND FIRST/NEXT reports.
    pub name: &'static str,
    /// The IO-map size.
    pub size: u16,
}

/// Module ID of Output.
pub const OUTPUT: u32 = 0x0002_0001;
/// Module ID of Input.
pub const INPUT: u32 = 0x0003_0001;
/// Module ID of LowSpeed.
pub const LOWSPEED: u32 = 0x000B_0001;
/// Module ID of Ui.
pub const UI: u32 = 0x000C_0001;
/// Module ID of Command.
pub const COMMAND: u32 = 0x0001_0001;

/// The module table in scheduler order.
pub const MODULES: &[Module] = &[
    Module {
        id: 0x0005_0001,
        name: "Comm.mod",
        size: 1896,
    },
    Module {
        id: INPUT,
        name: "Input.mod",
        size: 416,
    },
    Module {
        id: 0x0004_0001,
        name: "Button.mod",
        size: 36,
    },
    Module {
        id: 0x000A_0001,
        name: "Display.mod",
        size: 1720,
    },
    Module {
        id: 0x0009_0001,
        name: "Loader.mod",
        size: 8,
    },
    Module {
        id: LOWSPEED,
        name: "Low Speed.mod",
        size: 167,
    },
    Module {
        id: OUTPUT,
        name: "Output.mod",
        size: 100,
    },
    Module {
        id: 0x0008_0001,
        name: "Sound.mod",
        size: 30,
    },
    Module {
        id: 0x0006_0001,
        name: "IOCtrl.mod",
        size: 2,
    },
    Module {
        id: COMMAND,
        name: "Command.mod",
        size: 32828,
    },
    Module {
        id: UI,
        name: "Ui.mod",
        size: 40,
    },
];

/// Look a module up by ID.
pub fn module(id: u32) -> Option<&'static Module> {
    MODULES.iter().find(|m| m.id == id)
}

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
        assert_eq!(module(OUTPUT).map(|m| m.size), Some(100));
        assert_eq!(module(INPUT).map(|m| m.size), Some(416));
        assert_eq!(module(LOWSPEED).map(|m| m.size), Some(167));
        assert_eq!(module(UI).map(|m| m.size), Some(40));
        assert_eq!(module(0x1234), None);
    }
}
