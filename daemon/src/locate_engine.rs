//! The real [`Engine`]: an osmAG map loaded with `osmag`, solved with `locate`'s localizer.
//!
//! Loading does all the expensive work once (site index, AP index, radio map); solving a
//! window is then a pure `&self` call. A reload builds a whole new engine.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use locate::knn::{KnnDb, KnnOptions};
use locate::localize::{
    ApIndex, Fix, NoFix, NoFixReason, Oracle, PaperOptions, check_usable, known_aps, paper,
    survey_of,
};
use locate::radiomap::{RadioMap, RadioMapOptions};
use locate::site::{SiteIndex, WallSource};
use locate::window::Window;
use osmag::{MacAddr, Map, MapOptions};
use sha2::{Digest, Sha256};
use shm_protocol::pose::FixReason;

use crate::channels::MapChannels;
use crate::config::Method;
use crate::engine::{Engine, EngineLoader, Position, Solution, SolveOptions};
use crate::report::{MapApInfo, MapIdentity};

/// Residual above which a fix is published as `degraded` (the model explains it badly), dB.
pub const HIGH_RESIDUAL_DB: f64 = 15.0;

/// A loaded map with everything the solvers need.
pub struct LocateEngine {
    id: MapIdentity,
    map: Map,
    site: SiteIndex,
    paper_site: SiteIndex,
    index: ApIndex,
    radio: RadioMap,
    /// The fingerprint baseline, when there is a survey to build it from.
    knn: Option<KnnDb>,
    names: HashMap<i64, Option<String>>,
    /// The channels the map's APs transmit on (for `channels = "map"`).
    channels: MapChannels,
}

impl std::fmt::Debug for LocateEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocateEngine")
            .field("map", &self.id.path)
            .field("aps", &self.id.aps)
            .finish_non_exhaustive()
    }
}

impl LocateEngine {
    /// Parses `xml` (named `name` in errors) and builds the solvers; `min_aps` goes into the
    /// radio map's options. Calibrates on the map's own fingerprint nodes, if any.
    pub fn from_xml(xml: &str, name: &str, min_aps: u32) -> Result<LocateEngine, String> {
        LocateEngine::from_xml_with_survey(xml, name, min_aps, None)
    }

    /// Like [`LocateEngine::from_xml`], calibrating on `survey`'s fingerprint nodes (converted
    /// with this map's frame) instead of the map's own.
    pub fn from_xml_with_survey(
        xml: &str,
        name: &str,
        min_aps: u32,
        survey: Option<&Map>,
    ) -> Result<LocateEngine, String> {
        let map = Map::from_xml(xml, name, &MapOptions::default()).map_err(|e| e.to_string())?;
        if map.access_points().is_empty() {
            return Err(format!(
                "{name}: no AP nodes (osmAG:node:type=AP): the daemon needs an AP map such as `wifiloc map-aps` writes"
            ));
        }
        for w in map.warnings() {
            tracing::warn!("{name}: {w}");
        }
        let hash: [u8; 32] = Sha256::digest(xml.as_bytes()).into();
        let channels = MapChannels::derive(&map, survey);
        let site = SiteIndex::from_map(&map, WallSource::MapWalls);
        let paper_site = SiteIndex::from_map(&map, WallSource::AreaEdges);
        let aps = known_aps(&map);
        let index = ApIndex::new(aps);
        let survey = survey_of(survey.unwrap_or(&map), map.frame());
        if survey.poses.is_empty() {
            tracing::info!("no survey fingerprints: using the generic signal model");
        } else {
            tracing::info!(
                poses = survey.poses.len(),
                "calibrating the radio map on the survey"
            );
        }
        let opts = RadioMapOptions {
            min_aps,
            fallback_model: locate::model::stored_model(&map),
            ..RadioMapOptions::default()
        };
        let radio = RadioMap::build(&site, &index, &survey, opts);
        let knn = (!survey.poses.is_empty()).then(|| KnnDb::build(&survey, KnnOptions::default()));
        let names = map
            .access_points()
            .iter()
            .map(|a| (a.node_id, a.name.clone()))
            .collect();
        let id = MapIdentity {
            path: name.to_string(),
            hash,
            aps: u32::try_from(map.access_points().len()).unwrap_or(u32::MAX),
            bssids: u32::try_from(
                map.access_points()
                    .iter()
                    .map(|a| a.bssids.len())
                    .sum::<usize>(),
            )
            .unwrap_or(u32::MAX),
            levels: map.levels().to_vec(),
        };
        Ok(LocateEngine {
            id,
            map,
            site,
            paper_site,
            index,
            radio,
            knn,
            names,
            channels,
        })
    }

    /// Reads and loads a map file (and the survey file, if given).
    pub fn from_file(path: &Path, min_aps: u32) -> Result<LocateEngine, String> {
        LocateEngine::from_files(path, None, min_aps)
    }

    /// Reads and loads a map file, calibrating on `survey` when given.
    pub fn from_files(
        path: &Path,
        survey: Option<&Path>,
        min_aps: u32,
    ) -> Result<LocateEngine, String> {
        let xml = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let survey = match survey {
            Some(p) => Some(
                Map::from_file(p, &MapOptions::default()).map_err(|e| format!("survey: {e}"))?,
            ),
            None => None,
        };
        LocateEngine::from_xml_with_survey(
            &xml,
            &path.display().to_string(),
            min_aps,
            survey.as_ref(),
        )
    }

    /// The parsed map (the simulated source walks it).
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The site index (geometry for the simulator).
    pub fn site(&self) -> &SiteIndex {
        &self.site
    }

    /// The channels the map's APs transmit on, derived at load (tags, else the survey).
    pub fn map_channels(&self) -> &MapChannels {
        &self.channels
    }

    /// The radio map (its calibrated model drives the simulator).
    pub fn radio(&self) -> &RadioMap {
        &self.radio
    }

    fn centroid(&self, w: &Window) -> Result<Fix, NoFix> {
        // The localizer owns its copy of the index and radio map, so build it only for this
        // (rarely used) baseline.
        locate::localize::Localizer::new(&self.site, self.index.clone(), self.radio.clone())
            .solve_with(locate::localize::Method::Centroid, w, &Oracle::default())
    }
}

impl LocateEngine {
    /// The fingerprint baseline: position and floor of the nearest survey poses in signal space.
    fn solve_knn(&self, w: &Window, opts: &SolveOptions) -> Solution {
        let Some(db) = &self.knn else {
            return Solution::NoFix {
                reason: FixReason::NoMap,
                detail: "method knn needs survey fingerprints (--survey FILE)".into(),
                aps_used: 0,
            };
        };
        let mut obs = Vec::new();
        let counts = self
            .index
            .observe(w, locate::localize::BandFilter::Any, &mut obs);
        if let Err(nf) = check_usable(counts, opts.min_aps) {
            return Solution::NoFix {
                reason: no_fix_reason(&nf.reason),
                detail: nf.reason.to_string(),
                aps_used: counts.aps,
            };
        }
        let Some(k) = db.locate(w) else {
            return Solution::NoFix {
                reason: FixReason::TooFewAps,
                detail: "no survey fingerprint shares a BSSID with this window".into(),
                aps_used: counts.aps,
            };
        };
        let (lat, lon) = self.map.frame().to_wgs84(k.xy);
        let fh = self.site.floor_height_m();
        Solution::Fix(Position {
            xy: k.xy,
            level: k.level,
            z: self.map.level_z(k.level),
            lat,
            lon,
            area: self.map.area_at(k.level, k.xy).and_then(|a| a.name.clone()),
            cov: [k.cov[0][0], k.cov[0][1], k.cov[1][1]],
            cov_zz: (1.0 - k.level_share).clamp(0.0, 1.0) * fh * fh,
            level_confidence: k.level_share as f32,
            aps_used: counts.aps,
            residual_db: f64::NAN,
            degraded: None,
        })
    }
}

fn no_fix_reason(r: &NoFixReason) -> FixReason {
    match r {
        NoFixReason::EmptyWindow => FixReason::NoScans,
        NoFixReason::OnlyUnknown { .. } | NoFixReason::TooFewAps { .. } => FixReason::TooFewAps,
    }
}

impl Engine for LocateEngine {
    fn identity(&self) -> &MapIdentity {
        &self.id
    }

    fn solve(&self, w: &Window, opts: &SolveOptions) -> Solution {
        if opts.method == Method::Knn {
            return self.solve_knn(w, opts);
        }
        let result = match opts.method {
            Method::Robust => self.radio.solve(&self.site, &self.index, w),
            Method::Paper => paper(
                &self.paper_site,
                &self.index,
                w,
                &Oracle::default(),
                &PaperOptions::default(),
            ),
            Method::Centroid | Method::Knn => self.centroid(w),
        };
        let fix = match result {
            Ok(f) => f,
            Err(nf) => {
                return Solution::NoFix {
                    reason: no_fix_reason(&nf.reason),
                    detail: nf.reason.to_string(),
                    aps_used: nf.counts.aps,
                };
            }
        };
        let used = u32::try_from(fix.aps_used.len()).unwrap_or(u32::MAX);
        if let Err(nf) = check_usable(fix.counts, opts.min_aps) {
            return Solution::NoFix {
                reason: no_fix_reason(&nf.reason),
                detail: nf.reason.to_string(),
                aps_used: used,
            };
        }
        let (lat, lon) = fix
            .lat_lon
            .unwrap_or_else(|| self.map.frame().to_wgs84(fix.xy));
        let z = self.map.level_z(fix.level);
        let degraded = (fix.residual_db > HIGH_RESIDUAL_DB).then_some(FixReason::HighResidual);
        // Floor uncertainty as a height variance: wrong floor = one floor height off.
        let fh = self.site.floor_height_m();
        let cov_zz = (1.0 - fix.floor_confidence).clamp(0.0, 1.0) * fh * fh;
        Solution::Fix(Position {
            xy: fix.xy,
            level: fix.level,
            z,
            lat,
            lon,
            area: fix.area.clone().or_else(|| {
                self.map
                    .area_at(fix.level, fix.xy)
                    .and_then(|a| a.name.clone())
            }),
            cov: [fix.cov[0][0], fix.cov[0][1], fix.cov[1][1]],
            cov_zz,
            level_confidence: fix.floor_confidence as f32,
            aps_used: used,
            residual_db: fix.residual_db,
            degraded,
        })
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }

    fn match_ap(&self, bssid: MacAddr) -> Option<MapApInfo> {
        let aps = self.index.aps();
        let (i, _) = self.index.exact(bssid).first()?;
        let ap = aps.get(*i as usize)?;
        Some(MapApInfo {
            node_id: ap.id,
            name: self.names.get(&ap.id).cloned().flatten(),
            level: ap.level,
        })
    }
}

/// Loads map files into [`LocateEngine`]s for the daemon.
#[derive(Debug, Clone)]
pub struct LocateLoader {
    /// Fewest APs for a fix.
    pub min_aps: u32,
    /// The configured method (knn needs a survey).
    pub method: Method,
    /// Survey to calibrate on.
    pub survey: Option<std::path::PathBuf>,
}

impl EngineLoader for LocateLoader {
    fn load(&self, path: &Path) -> Result<Arc<dyn Engine>, String> {
        let e = LocateEngine::from_files(path, self.survey.as_deref(), self.min_aps)?;
        if self.method == Method::Knn && e.knn.is_none() {
            return Err(format!(
                "method knn needs survey fingerprints: pass --survey FILE (e.g. wifi_data.osm); {} has none",
                path.display()
            ));
        }
        Ok(Arc::new(e))
    }
}
