//! End-to-end tests across the ClickBAIT crates live in `tests/tests/`.
