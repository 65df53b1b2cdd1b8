//! `wifiloc calibrate`: fit the signal model (paper eq. 2–5) from a survey's learn APs.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use locate::calibrate::{CalibrationOptions, FitStats, calibrate};
use locate::geometry::MapGeometry;
use locate::model::{PathLoss, SignalModel};
use locate::selfcal::{SelfCalOptions, self_calibrate};
use serde::Serialize;

use super::map_aps::load_survey;

/// Arguments of `wifiloc calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The survey: an osmAG map with fingerprint nodes and `osmAG:WiFi:AP:learn` APs.
    #[arg(long)]
    pub survey: PathBuf,
    /// Without learn APs, estimate parameters and AP positions jointly instead of failing.
    #[arg(long = "self")]
    pub self_calibrate: bool,
    /// Use only poses tagged `osmAG:WiFi:Learn=true` (the paper's learning subset).
    #[arg(long)]
    pub learn_poses_only: bool,
    /// Count at most this many walls per link.
    #[arg(long)]
    pub max_walls: Option<u32>,
    /// Fit one parameter set for all bands only.
    #[arg(long)]
    pub single_band: bool,
    /// Floor height, m.
    #[arg(long, default_value_t = 3.2)]
    pub floor_height: f64,
    /// Write the fitted model as TOML (input for `map-aps --params`).
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// One JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct BandJson {
    band: &'static str,
    rssi0: f64,
    n: f64,
    wall_db: f64,
    floor_db: f64,
    los_pairs: usize,
    nlos_pairs: usize,
    floor_pairs: usize,
    residual_db: f64,
}

#[derive(Serialize)]
struct Out {
    survey: String,
    learn_aps: usize,
    self_calibrated: bool,
    rssi0: f64,
    n: f64,
    wall_db: f64,
    floor_db: f64,
    los_pairs: usize,
    nlos_pairs: usize,
    floor_pairs: usize,
    residual_db: f64,
    los_residual_db: f64,
    nlos_residual_db: f64,
    per_band: Vec<BandJson>,
    hygiene: locate::hygiene::HygieneReport,
    model: SignalModel,
}

fn band_json(b: osmag::Band, p: &PathLoss, s: &FitStats) -> BandJson {
    BandJson {
        band: b.label(),
        rssi0: p.rssi0,
        n: p.n,
        wall_db: p.wall_db,
        floor_db: p.floor_db,
        los_pairs: s.los_pairs,
        nlos_pairs: s.nlos_pairs,
        floor_pairs: s.floor_pairs,
        residual_db: s.residual_db,
    }
}

/// Runs `wifiloc calibrate`.
pub fn run(a: CalibrateArgs) -> anyhow::Result<ExitCode> {
    let s = load_survey(&a.survey, a.floor_height)?;
    let geom = MapGeometry(&s.map);
    let opts = CalibrationOptions {
        per_band: !a.single_band,
        max_walls: a.max_walls,
        learn_poses_only: a.learn_poses_only,
        floor_height_m: a.floor_height,
        ..CalibrationOptions::default()
    };
    let (cal, selfcal) = if s.learn.is_empty() {
        if !a.self_calibrate {
            bail!(
                "{}: no APs tagged osmAG:WiFi:AP:learn=true, so there are no known positions to \
                 calibrate against (pass --self to self-calibrate)",
                a.survey.display()
            );
        }
        let mut start = SignalModel::paper();
        start.floor_height_m = a.floor_height;
        let sc = self_calibrate(
            &s.survey,
            &geom,
            &start,
            &SelfCalOptions {
                calibration: opts,
                ..SelfCalOptions::default()
            },
        )
        .context("self-calibration failed")?;
        (sc.calibration, true)
    } else {
        (
            calibrate(&s.survey, &s.learn, &geom, &opts)
                .with_context(|| format!("calibration on {} failed", a.survey.display()))?,
            false,
        )
    };
    if let Some(p) = &a.save {
        let text = toml::to_string_pretty(&cal.model).context("cannot encode the model")?;
        osmag::write_atomic(p, text.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let d = &cal.model.default;
    let st = &cal.stats;
    if a.json {
        let out = Out {
            survey: a.survey.display().to_string(),
            learn_aps: s.learn.len(),
            self_calibrated: selfcal,
            rssi0: d.rssi0,
            n: d.n,
            wall_db: d.wall_db,
            floor_db: d.floor_db,
            los_pairs: st.los_pairs,
            nlos_pairs: st.nlos_pairs,
            floor_pairs: st.floor_pairs,
            residual_db: st.residual_db,
            los_residual_db: st.los_residual_db,
            nlos_residual_db: st.nlos_residual_db,
            per_band: cal
                .per_band
                .iter()
                .map(|(b, s)| band_json(*b, cal.model.for_band(Some(*b)), s))
                .collect(),
            hygiene: s.hygiene,
            model: cal.model.clone(),
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{} ({} learn APs{}, {} poses)",
            a.survey.display(),
            s.learn.len(),
            if selfcal { ", self-calibrated" } else { "" },
            s.survey.poses.len()
        );
        println!(
            "all bands: rssi0 {:.2} dBm  n {:.3}  wall_db {:.2}  floor_db {:.2}  residual_db \
             {:.2}  (los_pairs {}, nlos_pairs {}, floor_pairs {})",
            d.rssi0,
            d.n,
            d.wall_db,
            d.floor_db,
            st.residual_db,
            st.los_pairs,
            st.nlos_pairs,
            st.floor_pairs
        );
        for (b, bs) in &cal.per_band {
            let p = cal.model.for_band(Some(*b));
            println!(
                "{:>9}: rssi0 {:.2} dBm  n {:.3}  wall_db {:.2}  floor_db {:.2}  residual_db \
                 {:.2}  (los_pairs {}, nlos_pairs {}, floor_pairs {})",
                b.label(),
                p.rssi0,
                p.n,
                p.wall_db,
                p.floor_db,
                bs.residual_db,
                bs.los_pairs,
                bs.nlos_pairs,
                bs.floor_pairs
            );
        }
        println!(
            "hygiene: {} of {} readings removed",
            s.hygiene.removed(),
            s.hygiene.readings_in
        );
        if let Some(p) = &a.save {
            println!("wrote {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
