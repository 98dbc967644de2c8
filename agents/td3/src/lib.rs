//! The TD3 agent of the copilot.
