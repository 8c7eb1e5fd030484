//! Tasks as data (placeholder, see issue 5).
