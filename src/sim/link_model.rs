//! Latency and fault model (placeholder, see issue 3).
