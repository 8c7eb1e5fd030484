//! The integration tests, one module per area, built as one test binary. Forty binaries each
//! compiled the shared helpers again and linked the whole library: the test build's own part
//! took 184 s on a 2-core machine, against 155 s as one binary.
//! Run one area with `cargo nextest run -E 'test(/^usb_emulated::/)'` or
//! `cargo test --test integration usb_emulated::`.
//!
//! Most tests run the binary, or the library through the names at its top (`nxt_learn::{learn,
//! RunConfig, LinkSelector, Task, read_trace, …}`). Some reach further in, on purpose:
//! - `sim::{firmware, world, link_model}` and `link::sim` hold the virtual brick's answers and
//!   physics to the firmware source and the calibration directly, byte by byte;
//! - `brick`, `clock` and `robot` build a brick on a virtual clock over a scripted or recording
//!   link, to check the telegrams it sends;
//! - `pipeline::probe` drives `doctor`'s pipelining probe on such a link;
//! - `trace` and `run::outputs::read_steps` read recordings and `steps.csv` to compare runs;
//! - `model`, `learn` and `task` check the offline model and the agents against the thesis.

mod closed_pipe;
mod common;

mod bench_cli;
mod brick_keepalive;
mod brick_observe;
mod brick_safety;
mod cli_hints;
mod dashboard_browser;
mod dashboard_cli;
mod dashboard_end;
mod doctor_cli;
mod doctor_pipelining;
mod fleet;
mod hangup;
mod input_conflicts;
mod input_validation;
mod interop_nxt_python;
mod layers;
mod learning_collect;
mod learning_model_based;
mod learning_props;
mod learning_sim;
mod learning_sweep;
mod learning_thesis;
mod link_bluetooth;
mod link_hardware;
mod pipeline_choose;
mod pipelining;
mod pty_link_owner;
mod pty_server;
mod replay_fixtures;
mod replay_roundtrip;
mod report_plots;
mod resume_checks;
mod run_cli;
mod run_fixed_keys;
mod run_health;
mod run_history;
mod run_keys;
mod run_library;
mod run_lifecycle;
mod sweep_sim;
mod trace_read;
mod usb_emulated;
mod virtual_brick_commands;
mod virtual_brick_fuzz;
mod virtual_brick_iomap_layout;
mod virtual_brick_link;
mod virtual_brick_loader;
mod windows_wine;
mod wording;
mod world_calibration;
mod world_load;
mod world_physics;
mod world_proptest;
mod world_render;
