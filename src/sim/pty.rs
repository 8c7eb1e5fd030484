//! Pseudo-terminal server (placeholder, see issue 3).
