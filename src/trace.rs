//! The trace.jsonl recording format (placeholder, see issue 7).
