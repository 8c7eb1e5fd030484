//! SVG reports of a run directory (placeholder, see issue 6).
