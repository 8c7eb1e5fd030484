//! SVG rendering of arenas and trajectories (placeholder, see issue 3).
