//! Offline transition models (placeholder, see issue 5).
