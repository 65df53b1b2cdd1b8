//! Cross-crate end-to-end tests that need more than Cargo can give a test.
//!
//! The real-kernel test lives in `tests/hwsim/` (a qemu guest with `mac80211_hwsim`, run by
//! `tests/hwsim/run.sh` from `.ci/run`). Tests that drive the `wifiloc` binary as separate
//! processes live in `daemon/tests/`, because only the binary's own package gets
//! `CARGO_BIN_EXE_wifiloc`.
