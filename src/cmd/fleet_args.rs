//! The flags of `nxt-learn learn` that name several bricks (`--ports`, `--share`,
//! `--brick-fault`): parsed here, beside the learn command's own, and acted on by
//! [`super::fleet`].

use super::ranges;
use nxt_learn::fleet::Share;
use nxt_learn::sim::link_model::Fault;

/// `--share` as the command line spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ShareArg {
    /// Each brick learns alone.
    #[default]
    None,
    /// One agent for the fleet: every brick's transitions update it, every brick acts from it.
    Experience,
}

impl From<ShareArg> for Share {
    fn from(s: ShareArg) -> Self {
        match s {
            ShareArg::None => Share::None,
            ShareArg::Experience => Share::Experience,
        }
    }
}

/// `--ports`: a set of bricks named at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PortSet {
    /// Every NXT on USB that `nxt-learn list` shows as accessible.
    AllUsb,
}

/// Options for learning with several bricks at once.
#[derive(Debug, Clone, clap::Args)]
pub struct FleetArgs {
    /// Learn with every brick of a set at once: all-usb (every accessible NXT that
    /// `nxt-learn list` shows); with --port, those bricks too.
    #[arg(long, value_enum, value_name = "SET")]
    pub ports: Option<PortSet>,
    /// With several bricks (brick i seeded with --seed + i): none (each learns alone) or
    /// experience (one agent: every brick's transitions update it and every brick acts from
    /// it; at --speed max in a fixed order, so the fleet replays byte for byte).
    #[arg(long, value_enum, default_value = "none", value_name = "HOW")]
    pub share: ShareArg,
    /// With several bricks: a sim fault (as --fault) for brick N only (1-based, in --port
    /// order), e.g. 2:disconnect@5000 (repeatable).
    #[arg(long = "brick-fault", value_name = "N:FAULT", value_parser = brick_fault)]
    pub brick_faults: Vec<(usize, Fault)>,
}

fn brick_fault(s: &str) -> Result<(usize, Fault), String> {
    let (n, f) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: expected N:FAULT, e.g. 2:disconnect@5000"))?;
    let n: usize = n
        .parse()
        .ok()
        .filter(|&n| n >= 1)
        .ok_or_else(|| format!("{n:?}: the brick number counts from 1"))?;
    Ok((n - 1, ranges::fault(f)?))
}
