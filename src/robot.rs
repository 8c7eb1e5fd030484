//! Robot geometry and port assignment from configs/robot.toml (placeholder, see issue 3).
