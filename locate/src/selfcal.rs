//! Self-calibration (beyond the paper, which lists it as future work): with no AP of known
//! position, alternate between placing the best-heard APs with the current model and refitting
//! the model (eq. 2–5) against those placements, starting from sane defaults.
//!
//! The placements run without per-radio transmit-power offsets: with them, a wrong RSSI0 would
//! be absorbed by every AP's offset instead of being corrected by the refit.

use serde::{Deserialize, Serialize};

use crate::apmap::{MapApsOptions, Method, estimate_group, group_bssids, observations};
use crate::calibrate::{Calibration, CalibrationError, CalibrationOptions, calibrate};
use crate::geometry::Geometry;
use crate::model::SignalModel;
use crate::survey::{KnownAp, Survey};

/// How to self-calibrate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelfCalOptions {
    /// Alternations (place → refit).
    pub iterations: usize,
    /// APs used as anchors per round: the ones heard at the most poses.
    pub anchors: usize,
    /// Calibration options for each refit.
    pub calibration: CalibrationOptions,
    /// Mapping options for the placements (the method is forced to robust).
    pub mapping: MapApsOptions,
}

impl Default for SelfCalOptions {
    fn default() -> Self {
        SelfCalOptions {
            iterations: 8,
            anchors: 30,
            calibration: CalibrationOptions::default(),
            mapping: MapApsOptions::default(),
        }
    }
}

/// Result: the final calibration and the model after each round (to judge convergence).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelfCalibration {
    /// Final calibration (its stats are against the self-placed anchors).
    pub calibration: Calibration,
    /// Model after each round.
    pub history: Vec<SignalModel>,
    /// Anchors used in the last round.
    pub anchors: usize,
}

/// Self-calibrates from `start` (e.g. [`SignalModel::paper`]); `exclude` lists BSSIDs that are
/// not to be used as anchors.
pub fn self_calibrate<G: Geometry + ?Sized>(
    survey: &Survey,
    geom: &G,
    start: &SignalModel,
    opts: &SelfCalOptions,
) -> Result<SelfCalibration, CalibrationError> {
    let mut groups = group_bssids(survey, &[], &[], &opts.mapping.grouping);
    let mut heard: Vec<(usize, usize)> = groups
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let mut poses: Vec<usize> = observations(survey, g).iter().map(|o| o.pose).collect();
            poses.sort_unstable();
            poses.dedup();
            (poses.len(), i)
        })
        .collect();
    heard.sort_by(|a, b| b.cmp(a));
    heard.truncate(opts.anchors.max(1));
    let keep: Vec<usize> = heard.iter().map(|(_, i)| *i).collect();
    let mut i = 0;
    groups.retain(|_| {
        let k = keep.contains(&i);
        i += 1;
        k
    });
    // Offsets off: with them, a wrong RSSI0 would be absorbed per AP instead of corrected.
    let mut mapping = MapApsOptions {
        method: Method::Robust,
        ..opts.mapping.clone()
    };
    mapping.robust.fit_offsets = false;
    let mut model = start.clone();
    let mut history = Vec::new();
    let mut last: Option<Calibration> = None;
    let mut anchors = 0;
    for _ in 0..opts.iterations.max(1) {
        let known: Vec<KnownAp> = groups
            .iter()
            .filter_map(|g| estimate_group(survey, g, &model, geom, &mapping).ok())
            .map(|e| KnownAp {
                id: 0,
                xy: e.xy,
                level: e.level,
                bssids: e.group.bssids.clone(),
                learn: false,
            })
            .collect();
        anchors = known.len();
        let cal = calibrate(survey, &known, geom, &opts.calibration)?;
        model = cal.model.clone();
        history.push(model.clone());
        last = Some(cal);
    }
    let calibration = last.ok_or(CalibrationError::NoKnownAps)?;
    Ok(SelfCalibration {
        calibration,
        history,
        anchors,
    })
}
