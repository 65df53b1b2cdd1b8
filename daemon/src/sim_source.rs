//! The `sim` scan source on a real map: a simulated robot walks the map's rooms and
//! corridors hearing the map's APs through the calibrated signal model (`scanner::SimSource`
//! does the walking and the hearing; this module only turns an osmAG map into its inputs).

use std::collections::HashMap;
use std::time::Duration;

use locate::model::SignalModel;
use locate::sim::{FloorPlan, PlanArea, PlanDoor, SimAp, SimOptions};
use osmag::{AreaType, Band, Map};
use scanner::SimSource;

use crate::locate_engine::LocateEngine;

/// Time between simulated scans (a real active scan of a few channels takes about as long).
pub const SIM_SCAN_STEP: Duration = Duration::from_secs(1);

/// The walkable leaf areas of `map` and the doors between them.
pub fn floor_plan(map: &Map) -> FloorPlan {
    let areas = map.areas();
    let is_parent: Vec<bool> = {
        let mut v = vec![false; areas.len()];
        for a in areas {
            if let Some(p) = a.parent_index
                && let Some(slot) = v.get_mut(p)
            {
                *slot = true;
            }
        }
        v
    };
    let mut plan = FloorPlan::default();
    let mut by_name: HashMap<(i32, &str), usize> = HashMap::new();
    for (i, a) in areas.iter().enumerate() {
        let walkable = matches!(
            a.area_type,
            AreaType::Room | AreaType::Unspecified | AreaType::Other(_)
        );
        if !a.valid || is_parent[i] || !walkable {
            continue;
        }
        if let Some(n) = &a.name {
            by_name.insert((a.level, n.as_str()), plan.areas.len());
        }
        plan.areas.push(PlanArea {
            level: a.level,
            polygon: a.polygon.clone(),
        });
    }
    for p in map.passages() {
        let (Some(from), Some(to)) = (&p.from, &p.to) else {
            continue;
        };
        if let (Some(&a), Some(&b)) = (
            by_name.get(&(p.level, from.as_str())),
            by_name.get(&(p.level, to.as_str())),
        ) {
            plan.doors.push(PlanDoor {
                level: p.level,
                at: [(p.a[0] + p.b[0]) / 2.0, (p.a[1] + p.b[1]) / 2.0],
                a,
                b,
            });
        }
    }
    plan
}

/// A channel per band, as a typical enterprise AP would use.
fn channel(band: Option<Band>) -> (Band, u32) {
    match band {
        Some(Band::G2_4) => (Band::G2_4, 2437),
        Some(Band::G5_8) => (Band::G5_8, 5745),
        Some(Band::G6) => (Band::G6, 5955),
        Some(Band::G5) | None => (Band::G5, 5180),
    }
}

/// The map's APs as simulated transmitters (one radio per band, the map's BSSIDs).
pub fn sim_aps(map: &Map) -> Vec<SimAp> {
    map.access_points()
        .iter()
        .map(|ap| {
            let mut radios: Vec<(Band, u32, Vec<osmag::MacAddr>)> = Vec::new();
            for (mac, band) in &ap.bssids {
                let (b, ch) = channel(*band);
                match radios.iter_mut().find(|r| r.0 == b) {
                    Some(r) => r.2.push(*mac),
                    None => radios.push((b, ch, vec![*mac])),
                }
            }
            SimAp {
                xy: ap.xy,
                level: ap.level,
                radios,
                tx_offset_db: 0.0,
            }
        })
        .collect()
}

/// A looping simulated robot on `engine`'s map; `realtime` paces scans one step apart.
pub fn sim_source(engine: &LocateEngine, seed: u64, realtime: bool) -> Result<SimSource, String> {
    let map = engine.map();
    let plan = floor_plan(map);
    if plan.areas.is_empty() {
        return Err(format!(
            "{}: no walkable rooms or corridors for the simulated robot",
            map.source_name()
        ));
    }
    let aps = sim_aps(map);
    let mut model = SignalModel::single(engine.radio().calibration().model);
    model.floor_height_m = engine.site().floor_height_m();
    let opts = SimOptions {
        seed,
        scans_per_pose: 1,
        poses: 400,
        ..SimOptions::default()
    };
    let src = SimSource::new(&plan, engine.site(), &aps, &model, &opts, SIM_SCAN_STEP)
        .with_realtime(realtime)
        .with_looping(true);
    if src.is_empty() {
        return Err(format!(
            "{}: the simulated robot found no path through the map",
            map.source_name()
        ));
    }
    Ok(src)
}
