//! USB link via rusb (placeholder, see issue 4).
