//! The 2D world (placeholder, see issue 3).
