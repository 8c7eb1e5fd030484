//! The in-process virtual brick as a link (placeholder, see issue 3).
