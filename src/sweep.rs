//! The offline simulation study (placeholder, see issue 5).
