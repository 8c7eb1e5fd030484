//! Typed brick operations over any link (placeholder, see issue 4).
