//! The blocker agent of the copilot.
