//! The learning run loop (placeholder, see issue 6).
