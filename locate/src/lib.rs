//! The science of wifiloc: signal model, calibration, offline AP mapping, online robot
//! localization, fingerprint baseline, survey simulator and metrics.
//!
//! Architecture invariant: this crate does no I/O and spawns no threads. Every function is a
//! deterministic function of its inputs (seeded randomness only), so results are reproducible.

pub mod apeval;
pub mod apmap;
pub mod calibrate;
pub mod geometry;
pub mod hygiene;
pub mod knn;
pub mod localize;
pub mod metrics;
pub mod model;
pub mod radiomap;
pub mod selfcal;
pub mod sim;
pub mod site;
pub mod survey;
pub mod window;
