//! Helpers for the cross-process tests in `tests/tests/`: locating the built binaries,
//! free ports, temporary directories and child processes that are killed on drop.
