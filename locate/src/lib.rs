//! The science of wifiloc: signal model, calibration, offline AP mapping, online robot
//! localization, fingerprint baseline, survey simulator and metrics.
//!
//! Architecture invariant: this crate does no I/O and spawns no threads. Every function is a
//! deterministic function of its inputs (seeded randomness only), so results are reproducible.

pub mod geometry;
pub mod model;
pub mod survey;
pub mod hygiene;
pub mod calibrate;
pub mod apmap;
pub mod apeval;
pub mod sim;
pub mod selfcal;
pub mod knn;
pub mod localize;
pub mod metrics;
pub mod radiomap;
pub mod site;
pub mod window;
