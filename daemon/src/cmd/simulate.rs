//! `wifiloc simulate`: generate a survey over a real map (for tests, benchmarks, and planning
//! a survey before walking it).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use locate::geometry::MapGeometry;
use locate::model::{PathLoss, SignalModel};
use locate::sim::{SimAp, SimOptions, place_aps, plan_from_map, simulate};
use locate::survey::fingerprint_tags;
use osmag::{Band, Element, Map, MapOptions, NewAccessPoint};

/// Arguments of `wifiloc simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// The building (an osmAG map; fingerprint and AP nodes in it are dropped).
    #[arg(long)]
    pub map: PathBuf,
    /// The true APs: an osmAG file with AP nodes (e.g. AP_MAP.osm). Without it, use
    /// --random-aps.
    #[arg(long, required_unless_present = "random_aps")]
    pub aps: Option<PathBuf>,
    /// Place this many APs at random inside the building instead of reading --aps.
    #[arg(long, conflicts_with = "aps")]
    pub random_aps: Option<usize>,
    /// Where to write the survey (map + fingerprint nodes + learn APs).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the map with ALL true APs here (for `map-aps --truth`).
    #[arg(long)]
    pub truth_out: Option<PathBuf>,
    /// Mark the first K true APs as learn APs (written into the survey for calibration).
    #[arg(long, default_value_t = 11)]
    pub learn_aps: usize,
    /// RNG seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Log-normal shadowing σ, dB.
    #[arg(long, default_value_t = 4.0)]
    pub sigma: f64,
    /// Number of poses.
    #[arg(long, default_value_t = 1500)]
    pub poses: usize,
    /// Signal model (TOML as `calibrate --save` writes); default: the flags below.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// RSSI at 1 m, dBm.
    #[arg(long, default_value_t = -30.0)]
    pub rssi0: f64,
    /// Path-loss exponent.
    #[arg(long, default_value_t = 2.5)]
    pub n: f64,
    /// Mean attenuation per wall, dB.
    #[arg(long, default_value_t = 5.0)]
    pub wall_db: f64,
    /// Spread of each wall's attenuation, dB.
    #[arg(long, default_value_t = 2.0)]
    pub wall_sigma: f64,
    /// Attenuation per floor, dB.
    #[arg(long, default_value_t = 15.0)]
    pub floor_db: f64,
    /// Spread of AP transmit powers, dB (random APs only).
    #[arg(long, default_value_t = 2.0)]
    pub tx_sigma: f64,
    /// Scanner sensitivity, dBm.
    #[arg(long, default_value_t = -92.0)]
    pub sensitivity: f64,
    /// Fraction of outlier readings.
    #[arg(long, default_value_t = 0.02)]
    pub outlier_rate: f64,
    /// Floor height, m.
    #[arg(long, default_value_t = 3.2)]
    pub floor_height: f64,
}

fn radio_from_bssids(
    bssids: &[(osmag::MacAddr, Option<Band>)],
) -> Vec<(Band, u32, Vec<osmag::MacAddr>)> {
    let mut radios: Vec<(Band, u32, Vec<osmag::MacAddr>)> = Vec::new();
    for (m, b) in bssids {
        let band = b.unwrap_or(Band::G5);
        let freq = match band {
            Band::G2_4 => 2437,
            Band::G5 => 5180,
            Band::G5_8 => 5745,
            Band::G6 => 5955,
        };
        match radios.iter_mut().find(|(rb, _, ms)| {
            *rb == band && ms.first().map(|x| x.radio_key()) == Some(m.radio_key())
        }) {
            Some(r) => r.2.push(*m),
            None => radios.push((band, freq, vec![*m])),
        }
    }
    radios
}

/// Runs `wifiloc simulate`.
pub fn run(a: SimulateArgs) -> anyhow::Result<ExitCode> {
    let mopts = MapOptions {
        floor_height_m: a.floor_height,
    };
    let map = Map::from_file(&a.map, &mopts)
        .with_context(|| format!("cannot load map {}", a.map.display()))?;
    let plan = plan_from_map(&map);
    if plan.areas.is_empty() {
        bail!(
            "{}: no walkable areas (leaf ways tagged osmAG:type=area), nowhere to walk",
            a.map.display()
        );
    }
    let geom = MapGeometry(&map);
    let model = match &a.params {
        Some(p) => {
            let t = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            toml::from_str::<SignalModel>(&t)
                .with_context(|| format!("{}: not a signal model TOML", p.display()))?
        }
        None => {
            let mut m = SignalModel::single(PathLoss {
                rssi0: a.rssi0,
                n: a.n,
                wall_db: a.wall_db,
                floor_db: a.floor_db,
                max_walls: None,
                sigma_db: a.sigma,
            });
            m.floor_height_m = a.floor_height;
            m
        }
    };
    let aps: Vec<SimAp> = match (&a.aps, a.random_aps) {
        (Some(p), _) => {
            let am = Map::from_file(p, &mopts)
                .with_context(|| format!("cannot load APs {}", p.display()))?;
            let v: Vec<SimAp> = am
                .access_points()
                .iter()
                .filter(|ap| !ap.bssids.is_empty())
                .map(|ap| SimAp {
                    xy: map.frame().to_local(ap.lat, ap.lon),
                    level: ap.level,
                    radios: radio_from_bssids(&ap.bssids),
                    tx_offset_db: 0.0,
                })
                .collect();
            if v.is_empty() {
                bail!(
                    "{}: no AP nodes with BSSIDs (osmAG:node:type=AP, osmAG:WiFi:BSSID:...)",
                    p.display()
                );
            }
            v
        }
        (None, Some(n)) => place_aps(&plan, n, 5, a.tx_sigma, a.seed),
        (None, None) => bail!("give --aps FILE or --random-aps N"),
    };
    let opts = SimOptions {
        seed: a.seed,
        sigma_db: a.sigma,
        wall_sigma_db: a.wall_sigma,
        sensitivity_dbm: a.sensitivity,
        outlier_rate: a.outlier_rate,
        poses: a.poses,
        ..SimOptions::default()
    };
    let survey = simulate(&plan, &geom, &aps, &model, &opts);
    if survey.poses.is_empty() {
        bail!("{}: the simulated tour produced no poses", a.map.display());
    }
    // The building without old survey data.
    let mut doc = map.document().clone();
    doc.remove_nodes_where(|e| {
        e.tag("osmAG:node:type").is_some_and(|t| {
            t.trim().eq_ignore_ascii_case("fingerprint") || t.trim().eq_ignore_ascii_case("ap")
        })
    });
    let base = Map::from_document(doc.clone(), &a.map.display().to_string(), &mopts)
        .context("cannot rebuild the map")?;
    let mut id = doc.min_id().min(0) - 1;
    for pose in &survey.poses {
        let (lat, lon) = map.frame().to_wgs84(pose.xy);
        let mut e = Element::new(
            "node",
            vec![
                ("id".into(), id.to_string()),
                ("action".into(), "modify".into()),
                ("visible".into(), "true".into()),
                ("lat".into(), format!("{lat:.11}")),
                ("lon".into(), format!("{lon:.11}")),
            ],
        );
        for (k, v) in fingerprint_tags(pose) {
            e.push_tag(&k, &v);
        }
        doc.insert_node(e);
        id -= 1;
    }
    let new_ap = |ap: &SimAp, learn: bool| {
        let (lat, lon) = map.frame().to_wgs84(ap.xy);
        NewAccessPoint {
            lat,
            lon,
            level: ap.level,
            bssids: ap
                .radios
                .iter()
                .flat_map(|(b, _, ms)| ms.iter().map(move |m| (*m, Some(*b))))
                .collect(),
            name: None,
            extra_tags: if learn {
                vec![("osmAG:WiFi:AP:learn".into(), "True".into())]
            } else {
                Vec::new()
            },
        }
    };
    let learn: Vec<NewAccessPoint> = aps
        .iter()
        .take(a.learn_aps)
        .map(|ap| new_ap(ap, true))
        .collect();
    let out = Map::from_document(doc, &a.out.display().to_string(), &mopts)
        .context("cannot build the survey map")?
        .with_access_points(&learn, false)
        .context("cannot add the learn APs")?;
    out.write_atomic(&a.out)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    if let Some(t) = &a.truth_out {
        let all: Vec<NewAccessPoint> = aps.iter().map(|ap| new_ap(ap, false)).collect();
        base.with_access_points(&all, false)
            .context("cannot add the true APs")?
            .write_atomic(t)
            .with_context(|| format!("cannot write {}", t.display()))?;
    }
    println!(
        "wrote {}: {} poses, {} readings, {} APs ({} as learn APs)",
        a.out.display(),
        survey.poses.len(),
        survey.reading_count(),
        aps.len(),
        learn.len()
    );
    Ok(ExitCode::SUCCESS)
}
