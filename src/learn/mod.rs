//! The Q-learning agent (placeholder, see issue 5).
