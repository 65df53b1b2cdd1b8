//! `wifiloc eval`: every fingerprint node of a test file as a query against its true position,
//! for one method or all side by side (the paper's Table I).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use locate::geometry::Geometry as _;
use locate::geometry::P2;
use locate::knn::{KnnDb, KnnOptions};
use locate::localize::{ApIndex, Fix, Localizer, Method, NoFix, Oracle, known_aps, survey_of};
use locate::metrics::{ErrorStats, coverage95};
use locate::radiomap::{RadioMap, RadioMapOptions, pose_window};
use locate::site::{SiteIndex, WallSource};
use locate::survey::Survey;
use locate::window::WindowOptions;
use osmag::{Map, MapOptions};
use serde::Serialize;
use wifiloc::reference::{ReferenceFix, parse_reference};

/// `println!` that reports a closed stdout (e.g. `| head`) as an error instead of panicking.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($t)*)
    }};
}

/// Which method `eval` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MethodArg {
    /// Ours (default): radio map from the AP map + survey, finds floor and building itself.
    Robust,
    /// The paper's method as the authors' code implements it.
    Paper,
    /// Weighted centroid of the 4 strongest APs.
    Centroid,
    /// Weighted k-NN fingerprinting (needs --fingerprints or --survey).
    Knn,
    /// Every method (and the paper with and without hints) side by side.
    All,
}

/// Options shared by `locate`, `eval` and `plot` to build the online solver.
#[derive(Debug, Clone, clap::Args)]
pub struct SolverArgs {
    /// osmAG map with the AP nodes (e.g. AP_MAP.osm).
    #[arg(long)]
    pub aps: PathBuf,
    /// Survey osmAG file (e.g. wifi_data.osm) our method calibrates on and builds its radio
    /// map from; without it our method uses a generic model (no per-AP offsets, no survey map).
    #[arg(long)]
    pub survey: Option<PathBuf>,
    /// Override radio-map options as JSON, e.g. '{"kernel_m":3.0}' (see RadioMapOptions).
    #[arg(long)]
    pub radio_opts: Option<String>,
}

/// `wifiloc eval` arguments.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub solver: SolverArgs,
    /// osmAG file whose fingerprint nodes are the test queries (true positions).
    #[arg(long, required_unless_present_any = ["cv", "simulate"])]
    pub test: Option<PathBuf>,
    /// Blocked k-fold cross-validation of our method on the survey itself (tuning without
    /// touching test data): the survey is cut into K consecutive blocks; each block is
    /// located with a radio map built from the other blocks.
    #[arg(long)]
    pub cv: Option<usize>,
    /// Simulated evaluation on the AP map's building: simulated APs, survey and test poses
    /// (σ from --sim-sigma), our method vs the Cramér–Rao bound.
    #[arg(long)]
    pub simulate: bool,
    /// Shadowing σ of the simulation, dB.
    #[arg(long, default_value_t = 4.0)]
    pub sim_sigma: f64,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 7)]
    pub sim_seed: u64,
    /// Method to evaluate.
    #[arg(long, value_enum, default_value_t = MethodArg::Robust)]
    pub method: MethodArg,
    /// Fingerprint database for `knn` (defaults to --survey).
    #[arg(long)]
    pub fingerprints: Option<PathBuf>,
    /// Hand the paper's method the true floor (comparison only).
    #[arg(long)]
    pub oracle_floor: bool,
    /// Hand the paper's method the building containing the true position (comparison only).
    #[arg(long)]
    pub oracle_building: bool,
    /// k of the weighted-centroid baseline.
    #[arg(long, default_value_t = 4)]
    pub centroid_k: usize,
    /// k of the k-NN baseline.
    #[arg(long, default_value_t = 5)]
    pub knn_k: usize,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write one JSON line per point (id, lat, lon, level, err_m, ...).
    #[arg(long)]
    pub fixes: Option<PathBuf>,
    /// Evaluate only the test node with this id (debugging).
    #[arg(long)]
    pub only: Option<i64>,
    /// Another implementation's per-point output on the same test file (the authors'
    /// `reference_fixes_*.json`, or our own `--fixes` JSON lines): shown as a row of the table,
    /// and every method is compared with it point by point.
    #[arg(long, value_name = "FILE")]
    pub reference: Option<PathBuf>,
    /// Label of the reference row (default: "reference: FILE NAME").
    #[arg(long, value_name = "TEXT", requires = "reference")]
    pub reference_label: Option<String>,
}

/// Everything the online methods need, loaded once.
pub struct Solver {
    /// The AP map.
    pub map: Map,
    /// Site with the map's door-cut walls (our method, centroid).
    pub site: SiteIndex,
    /// Site with every area edge as a wall (the authors' geometry, for the paper's method).
    pub paper_site: SiteIndex,
    /// BSSID → AP index.
    pub index: ApIndex,
    /// Our radio map.
    pub radio: RadioMap,
    /// Survey poses in the AP map's frame (empty without --survey).
    pub survey: Survey,
    /// Fingerprint nodes of the survey file and the bytes they take (for the storage report).
    pub survey_storage: Option<(usize, usize)>,
}

/// Matches top-level nodes of one `osmAG:node:type`, for storage accounting.
fn node_type(t: &'static str) -> impl FnMut(&osmag::Element) -> bool {
    move |e| e.tag("osmAG:node:type") == Some(t)
}

/// Loads an osmAG file with a readable error naming it.
pub fn load_map(path: &Path) -> anyhow::Result<Map> {
    Map::from_file(path, &MapOptions::default())
        .with_context(|| format!("cannot load osmAG map {}", path.display()))
}

impl Solver {
    /// Loads the AP map (and survey) and builds the sites and the radio map.
    pub fn load(a: &SolverArgs) -> anyhow::Result<Solver> {
        let map = load_map(&a.aps)?;
        if map.access_points().is_empty() {
            anyhow::bail!(
                "{}: no AP nodes (osmAG:node:type=AP); expected an AP map such as AP_MAP.osm",
                a.aps.display()
            );
        }
        let site = SiteIndex::from_map(&map, WallSource::MapWalls);
        let paper_site = SiteIndex::from_map(&map, WallSource::AreaEdges);
        let index = ApIndex::new(known_aps(&map));
        let (survey, survey_storage) = match &a.survey {
            Some(p) => {
                let s = load_map(p)?;
                let storage = s.document().node_storage(node_type("fingerprint"));
                (survey_of(&s, map.frame()), Some(storage))
            }
            None => (Survey::default(), None),
        };
        let mut opts = radio_opts(a)?;
        if opts.fallback_model.is_none() {
            opts.fallback_model = locate::model::stored_model(&map);
        }
        let t = Instant::now();
        let radio = RadioMap::build(&site, &index, &survey, opts);
        tracing::info!(
            cells = radio.cell_count(),
            ms = t.elapsed().as_millis() as u64,
            calibration = ?radio.calibration().model,
            "radio map built"
        );
        for l in paper_site.levels() {
            tracing::info!(level = l, outlines = ?paper_site.outline_info(l), walls = paper_site.wall_count(l), "building outlines");
        }
        Ok(Solver {
            map,
            site,
            paper_site,
            index,
            radio,
            survey,
            survey_storage,
        })
    }

    /// A localizer over this solver (borrows it).
    pub fn localizer(&self) -> Localizer<'_> {
        Localizer::new(&self.site, self.index.clone(), self.radio.clone())
            .with_paper_site(&self.paper_site)
    }
}

/// One evaluated query.
#[derive(Debug, Clone, Serialize)]
pub struct PointResult {
    /// Node id of the test point.
    pub id: i64,
    /// Estimated latitude.
    pub lat: Option<f64>,
    /// Estimated longitude.
    pub lon: Option<f64>,
    /// Estimated level.
    pub level: Option<i32>,
    /// 2D error, m (None for no-fix).
    pub err_m: Option<f64>,
    /// True level.
    pub true_level: i32,
    /// True position, local frame.
    pub true_xy: P2,
    /// Estimated position, local frame.
    pub xy: Option<P2>,
    /// Covariance of the fix.
    pub cov: Option<[[f64; 2]; 2]>,
    /// No-fix reason.
    pub no_fix: Option<String>,
    /// Solve time, µs.
    pub solve_us: f64,
}

/// Summary of one method.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Method label.
    pub method: String,
    /// Points with a fix.
    pub n: usize,
    /// Mean error, m.
    pub mean_m: f64,
    /// Std of the error, m.
    pub std_m: f64,
    /// RMSE, m.
    pub rmse_m: f64,
    /// 95th percentile, m.
    pub p95_m: f64,
    /// Maximum, m.
    pub max_m: f64,
    /// Fraction of fixes on the true level.
    pub floor_accuracy: f64,
    /// Points without a fix.
    pub no_fix: usize,
    /// Median solve time, µs.
    pub median_solve_us: f64,
    /// Fraction of true positions inside the fix's 95 % ellipse (NaN → null: no covariances).
    pub coverage95: f64,
    /// Point-by-point agreement with `--reference`, when given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub agreement: Option<Agreement>,
}

/// How closely a method's fixes follow the reference's, over points both fixed.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Agreement {
    /// Points both fixed.
    pub n: usize,
    /// Points whose fixes are within 5 cm of each other (the same solution).
    pub within_5cm: usize,
    /// Points within 0.5 m.
    pub within_50cm: usize,
    /// Points on the same level.
    pub same_level: usize,
    /// Median distance between the two fixes, m.
    pub median_m: f64,
    /// Mean distance between the two fixes, m.
    pub mean_m: f64,
}

/// The reference's fixes as evaluated points of the test set, keyed by position in `test`.
fn reference_results(
    refs: &[ReferenceFix],
    test: &Survey,
    frame: &osmag::LocalFrame,
) -> Vec<PointResult> {
    test.poses
        .iter()
        .map(|pose| {
            let r = refs
                .binary_search_by_key(&pose.id, |r| r.id)
                .ok()
                .map(|i| &refs[i]);
            let xy = r
                .and_then(|r| r.lat_lon)
                .map(|(lat, lon)| frame.to_local(lat, lon));
            PointResult {
                id: pose.id,
                lat: r.and_then(|r| r.lat_lon).map(|x| x.0),
                lon: r.and_then(|r| r.lat_lon).map(|x| x.1),
                level: r.and_then(|r| r.level),
                err_m: xy
                    .map(|xy| ((xy[0] - pose.xy[0]).powi(2) + (xy[1] - pose.xy[1]).powi(2)).sqrt()),
                true_level: pose.level,
                true_xy: pose.xy,
                xy,
                cov: None,
                no_fix: match r {
                    None => Some("not in the reference file".into()),
                    Some(r) if r.lat_lon.is_none() => Some("no fix in the reference".into()),
                    Some(_) => None,
                },
                solve_us: r.and_then(|r| r.seconds).map_or(f64::NAN, |t| t * 1e6),
            }
        })
        .collect()
}

fn agreement(ours: &[PointResult], reference: &[PointResult]) -> Agreement {
    let mut d = Vec::new();
    let mut same_level = 0;
    for (a, b) in ours.iter().zip(reference) {
        debug_assert_eq!(a.id, b.id);
        if let (Some(p), Some(q)) = (a.xy, b.xy) {
            d.push(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt());
            same_level += usize::from(a.level == b.level);
        }
    }
    let within = |m: f64| d.iter().filter(|&&x| x <= m).count();
    let stats = ErrorStats::of(&d);
    let mut sorted = d.clone();
    sorted.sort_by(f64::total_cmp);
    Agreement {
        n: d.len(),
        within_5cm: within(0.05),
        within_50cm: within(0.5),
        same_level,
        median_m: if sorted.is_empty() {
            f64::NAN
        } else {
            locate::metrics::percentile_sorted(&sorted, 50.0)
        },
        mean_m: stats.mean,
    }
}

fn summarize(method: &str, res: &[PointResult]) -> Summary {
    let errs: Vec<f64> = res.iter().filter_map(|r| r.err_m).collect();
    let s = ErrorStats::of(&errs);
    let fixed: Vec<&PointResult> = res.iter().filter(|r| r.err_m.is_some()).collect();
    let floor_ok = fixed
        .iter()
        .filter(|r| r.level == Some(r.true_level))
        .count();
    let mut t: Vec<f64> = res
        .iter()
        .map(|r| r.solve_us)
        .filter(|t| t.is_finite())
        .collect();
    t.sort_by(f64::total_cmp);
    let cov_pairs: Vec<(P2, [[f64; 2]; 2])> = fixed
        .iter()
        .filter_map(|r| {
            let xy = r.xy?;
            Some(([xy[0] - r.true_xy[0], xy[1] - r.true_xy[1]], r.cov?))
        })
        .collect();
    Summary {
        method: method.into(),
        n: s.n,
        mean_m: s.mean,
        std_m: s.std,
        rmse_m: s.rmse,
        p95_m: s.p95,
        max_m: s.max,
        floor_accuracy: if fixed.is_empty() {
            0.0
        } else {
            floor_ok as f64 / fixed.len() as f64
        },
        no_fix: res.len() - fixed.len(),
        median_solve_us: if t.is_empty() {
            f64::NAN
        } else {
            locate::metrics::percentile_sorted(&t, 50.0)
        },
        coverage95: coverage95(&cov_pairs),
        agreement: None,
    }
}

/// Runs one method over the test points.
fn run_method(
    solver: &Solver,
    loc: &Localizer<'_>,
    knn: Option<&KnnDb>,
    test: &Survey,
    method: MethodArg,
    oracle_floor: bool,
    oracle_building: bool,
) -> anyhow::Result<Vec<PointResult>> {
    let wopts = WindowOptions::default();
    let mut out = Vec::with_capacity(test.poses.len());
    for pose in &test.poses {
        let w = pose_window(&pose.readings, &wopts);
        let oracle = Oracle {
            level: oracle_floor.then_some(pose.level),
            building_of: oracle_building.then_some(pose.xy),
        };
        let t = Instant::now();
        let fix: Result<Fix, NoFix> = match method {
            MethodArg::Robust => loc.solve(&w),
            MethodArg::Paper => loc.solve_with(Method::Paper, &w, &oracle),
            MethodArg::Centroid => loc.solve_with(Method::Centroid, &w, &oracle),
            MethodArg::Knn => {
                let db = knn.context("knn needs --fingerprints DB (or --survey)")?;
                knn_fix(db, &solver.site, &w)
            }
            MethodArg::All => unreachable_all()?,
        };
        let solve_us = t.elapsed().as_secs_f64() * 1e6;
        out.push(match fix {
            Ok(f) => {
                let e = ((f.xy[0] - pose.xy[0]).powi(2) + (f.xy[1] - pose.xy[1]).powi(2)).sqrt();
                PointResult {
                    id: pose.id,
                    lat: f.lat_lon.map(|x| x.0),
                    lon: f.lat_lon.map(|x| x.1),
                    level: Some(f.level),
                    err_m: Some(e),
                    true_level: pose.level,
                    true_xy: pose.xy,
                    xy: Some(f.xy),
                    cov: Some(f.cov),
                    no_fix: None,
                    solve_us,
                }
            }
            Err(nf) => PointResult {
                id: pose.id,
                lat: None,
                lon: None,
                level: None,
                err_m: None,
                true_level: pose.level,
                true_xy: pose.xy,
                xy: None,
                cov: None,
                no_fix: Some(nf.reason.to_string()),
                solve_us,
            },
        });
    }
    Ok(out)
}

/// A k-NN answer as a fix (the baseline has no AP list or residual of its own).
fn knn_fix(db: &KnnDb, site: &SiteIndex, w: &locate::window::Window) -> Result<Fix, NoFix> {
    match db.locate(w) {
        Some(k) => Ok(Fix {
            method: "knn".into(),
            xy: k.xy,
            lat_lon: site.wgs84(k.xy),
            level: k.level,
            floor_confidence: k.level_share,
            area: site.area_name(k.level, k.xy).map(str::to_owned),
            cov: k.cov,
            aps_used: Vec::new(),
            residual_db: 0.0,
            counts: Default::default(),
        }),
        None => Err(NoFix {
            reason: locate::localize::NoFixReason::OnlyUnknown {
                heard: w.bss.len() as u32,
            },
            counts: Default::default(),
        }),
    }
}

fn unreachable_all() -> anyhow::Result<Result<Fix, NoFix>> {
    anyhow::bail!("internal: 'all' is expanded before running")
}

fn print_table(rows: &[Summary]) -> std::io::Result<()> {
    outln!(
        "{:<28} {:>4} {:>9} {:>8} {:>8} {:>8} {:>8} {:>7} {:>6} {:>7} {:>9}",
        "method",
        "n",
        "mean (m)",
        "std (m)",
        "RMSE",
        "p95",
        "max",
        "floor",
        "nofix",
        "cov95",
        "solve µs"
    )?;
    let or_dash = |v: f64, text: String| if v.is_finite() { text } else { "-".into() };
    for s in rows {
        outln!(
            "{:<28} {:>4} {:>9.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>6.1}% {:>6} {:>7} {:>9}",
            s.method,
            s.n,
            s.mean_m,
            s.std_m,
            s.rmse_m,
            s.p95_m,
            s.max_m,
            100.0 * s.floor_accuracy,
            s.no_fix,
            or_dash(s.coverage95, format!("{:.0}%", 100.0 * s.coverage95)),
            or_dash(s.median_solve_us, format!("{:.1}", s.median_solve_us)),
        )?;
    }
    let with_agreement: Vec<(&Summary, &Agreement)> = rows
        .iter()
        .filter_map(|s| Some((s, s.agreement.as_ref()?)))
        .collect();
    if let Some(label) = rows
        .iter()
        .find(|s| s.agreement.is_none())
        .filter(|_| !with_agreement.is_empty())
    {
        outln!(
            "\nagreement with {} (fixes compared point by point):",
            label.method
        )?;
        outln!(
            "{:<28} {:>4} {:>8} {:>8} {:>8} {:>10} {:>9}",
            "method",
            "n",
            "≤ 5 cm",
            "≤ 0.5 m",
            "level",
            "median (m)",
            "mean (m)"
        )?;
        for (s, a) in with_agreement {
            outln!(
                "{:<28} {:>4} {:>8} {:>8} {:>8} {:>10.2} {:>9.2}",
                s.method,
                a.n,
                a.within_5cm,
                a.within_50cm,
                a.same_level,
                a.median_m,
                a.mean_m
            )?;
        }
    }
    Ok(())
}

/// Writes JSON lines atomically (temp file + rename).
pub fn write_jsonl<T: Serialize>(path: &Path, rows: &[T]) -> anyhow::Result<()> {
    let mut buf = Vec::new();
    for r in rows {
        serde_json::to_writer(&mut buf, r)?;
        buf.push(b'\n');
    }
    write_atomic(path, &buf)
}

/// Writes bytes atomically next to `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file path", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let res = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    res.with_context(|| format!("cannot write {}", path.display()))
}

fn radio_opts(a: &SolverArgs) -> anyhow::Result<RadioMapOptions> {
    let mut opts = RadioMapOptions::default();
    if let Some(j) = &a.radio_opts {
        let mut v = serde_json::to_value(opts)?;
        let o: serde_json::Value = serde_json::from_str(j)
            .with_context(|| format!("--radio-opts: not a JSON object: {j}"))?;
        let (Some(dst), Some(src)) = (v.as_object_mut(), o.as_object()) else {
            anyhow::bail!("--radio-opts: expected a JSON object like '{{\"kernel_m\":3.0}}'");
        };
        for (k, val) in src {
            if !dst.contains_key(k) {
                anyhow::bail!("--radio-opts: unknown option {k:?}");
            }
            dst.insert(k.clone(), val.clone());
        }
        opts = serde_json::from_value(v).context("--radio-opts: bad value")?;
    }
    Ok(opts)
}

fn locate_all(
    site: &SiteIndex,
    index: &ApIndex,
    radio: &RadioMap,
    queries: &Survey,
) -> Vec<PointResult> {
    let wopts = WindowOptions::default();
    queries
        .poses
        .iter()
        .map(|pose| {
            let w = pose_window(&pose.readings, &wopts);
            let t = Instant::now();
            let fix = radio.solve(site, index, &w);
            let solve_us = t.elapsed().as_secs_f64() * 1e6;
            point_result(pose, fix, solve_us)
        })
        .collect()
}

fn point_result(
    pose: &locate::survey::Pose,
    fix: Result<Fix, NoFix>,
    solve_us: f64,
) -> PointResult {
    match fix {
        Ok(f) => PointResult {
            id: pose.id,
            lat: f.lat_lon.map(|x| x.0),
            lon: f.lat_lon.map(|x| x.1),
            level: Some(f.level),
            err_m: Some(((f.xy[0] - pose.xy[0]).powi(2) + (f.xy[1] - pose.xy[1]).powi(2)).sqrt()),
            true_level: pose.level,
            true_xy: pose.xy,
            xy: Some(f.xy),
            cov: Some(f.cov),
            no_fix: None,
            solve_us,
        },
        Err(nf) => PointResult {
            id: pose.id,
            lat: None,
            lon: None,
            level: None,
            err_m: None,
            true_level: pose.level,
            true_xy: pose.xy,
            xy: None,
            cov: None,
            no_fix: Some(nf.reason.to_string()),
            solve_us,
        },
    }
}

fn run_cv(solver: &Solver, k: usize, a: &EvalArgs) -> anyhow::Result<ExitCode> {
    let opts = radio_opts(&a.solver)?;
    let n = solver.survey.poses.len();
    if n == 0 || k < 2 {
        anyhow::bail!("--cv needs --survey with poses and K ≥ 2");
    }
    let mut all = Vec::new();
    for f in 0..k {
        let (lo, hi) = (f * n / k, (f + 1) * n / k);
        let train = Survey {
            poses: solver.survey.poses[..lo]
                .iter()
                .chain(&solver.survey.poses[hi..])
                .cloned()
                .collect(),
        };
        let test = Survey {
            poses: solver.survey.poses[lo..hi].to_vec(),
        };
        let radio = RadioMap::build(&solver.site, &solver.index, &train, opts);
        all.extend(locate_all(&solver.site, &solver.index, &radio, &test));
    }
    let s = summarize(&format!("robust, {k}-fold survey CV"), &all);
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&s)?)?;
    } else {
        print_table(&[s])?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_sim(solver: &Solver, a: &EvalArgs) -> anyhow::Result<ExitCode> {
    use locate::model::{PathLoss, SignalModel};
    use locate::sim::{SimOptions, place_aps, plan_from_map, simulate};
    let plan = plan_from_map(&solver.map);
    // Truth: the model the real survey calibration found (or a generic one without survey),
    // with the requested shadowing σ.
    let truth = PathLoss {
        sigma_db: a.sim_sigma,
        ..solver.radio.calibration().model
    };
    let model = SignalModel::single(truth);
    let sim_aps = place_aps(&plan, solver.index.aps().len(), 5, 3.0, a.sim_seed);
    let known: Vec<locate::survey::KnownAp> = sim_aps
        .iter()
        .enumerate()
        .map(|(i, ap)| ap.known(i as i64 + 1))
        .collect();
    let index = ApIndex::new(known);
    let base = SimOptions {
        sigma_db: a.sim_sigma,
        ..SimOptions::default()
    };
    let survey = simulate(
        &plan,
        &solver.site,
        &sim_aps,
        &model,
        &SimOptions {
            seed: a.sim_seed,
            ..base
        },
    );
    let mut test = simulate(
        &plan,
        &solver.site,
        &sim_aps,
        &model,
        &SimOptions {
            seed: a.sim_seed + 1000,
            poses: 300,
            ..base
        },
    );
    for (i, p) in test.poses.iter_mut().enumerate() {
        p.id = i as i64;
    }
    let opts = radio_opts(&a.solver)?;
    let radio = RadioMap::build(&solver.site, &index, &survey, opts);
    let res = locate_all(&solver.site, &index, &radio, &test);
    {
        let wopts = WindowOptions::default();
        let mut obs = Vec::new();
        for (pose, r) in test.poses.iter().zip(&res).take(6) {
            let w = pose_window(&pose.readings, &wopts);
            index.observe(&w, opts.band, &mut obs);
            let xy = r.xy.unwrap_or(pose.xy);
            let lv = r.level.unwrap_or(pose.level);
            let rows: Vec<(f64, Option<f64>, Option<f64>)> = obs
                .iter()
                .map(|o| {
                    (
                        o.rssi_dbm,
                        radio.predict(o.ap, pose.level, pose.xy).map(|v| v.round()),
                        radio.predict(o.ap, lv, xy).map(|v| v.round()),
                    )
                })
                .collect();
            tracing::debug!(truth = ?pose.xy, tl = pose.level, fix = ?xy, fl = lv, ?rows, "sim point (measured, at truth, at fix)");
        }
    }
    // Cramér–Rao bound for the same geometry: the APs each fix used, the true model.
    let mut crb = Vec::new();
    let wopts = WindowOptions::default();
    let mut obs = Vec::new();
    for pose in &test.poses {
        let w = pose_window(&pose.readings, &wopts);
        index.observe(&w, opts.band, &mut obs);
        let aps3: Vec<[f64; 3]> = obs
            .iter()
            .map(|o| {
                let ap = &index.aps()[o.ap];
                [ap.xy[0], ap.xy[1], solver.site.level_z(ap.level)]
            })
            .collect();
        if let Some(c) = locate::metrics::crb_trace(
            pose.xy,
            solver.site.level_z(pose.level),
            &aps3,
            truth.n,
            a.sim_sigma,
        ) {
            crb.push(c);
        }
    }
    let crb_rmse = (crb.iter().sum::<f64>() / crb.len().max(1) as f64).sqrt();
    let s = summarize(&format!("robust, simulated σ={} dB", a.sim_sigma), &res);
    // The baselines on the same simulated scans: the paper's method with its published
    // parameters and with the simulation's true model (its best case), the centroid, and k-NN
    // with the simulated survey as its fingerprint database.
    let run = |method: Method, paper: Option<&PathLoss>| -> Vec<PointResult> {
        let mut loc = Localizer::new(&solver.site, index.clone(), radio.clone())
            .with_paper_site(&solver.paper_site);
        loc.centroid.k = a.centroid_k;
        if let Some(m) = paper {
            loc.paper.rssi0 = m.rssi0;
            loc.paper.n = m.n;
            loc.paper.wall_db = m.wall_db;
        }
        test.poses
            .iter()
            .map(|pose| {
                let w = pose_window(&pose.readings, &wopts);
                let t = Instant::now();
                let f = loc.solve_with(method, &w, &Oracle::default());
                point_result(pose, f, t.elapsed().as_secs_f64() * 1e6)
            })
            .collect()
    };
    let c = summarize(
        &format!("centroid (k={}), simulated", a.centroid_k),
        &run(Method::Centroid, None),
    );
    let paper_pub = summarize("paper (its parameters)", &run(Method::Paper, None));
    let paper_true = summarize("paper (true sim model)", &run(Method::Paper, Some(&truth)));
    let knn = {
        let db = KnnDb::build(
            &survey,
            KnnOptions {
                k: a.knn_k,
                ..KnnOptions::default()
            },
        );
        let res: Vec<PointResult> = test
            .poses
            .iter()
            .map(|pose| {
                let w = pose_window(&pose.readings, &wopts);
                let t = Instant::now();
                let f = knn_fix(&db, &solver.site, &w);
                point_result(pose, f, t.elapsed().as_secs_f64() * 1e6)
            })
            .collect();
        summarize(&format!("knn (k={}), simulated", a.knn_k), &res)
    };
    if a.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "robust": s, "centroid": c, "paper": paper_pub, "paper_true_model": paper_true,
                "knn": knn, "crb_rmse_m": crb_rmse,
                "rmse_over_crb": s.rmse_m / crb_rmse,
                "calibration": radio.calibration().model,
            }))?
        )?;
    } else {
        outln!(
            "simulation: {} APs, {} survey poses, {} test poses, σ = {} dB\n  truth  {:?}\n  fitted {:?}",
            index.aps().len(),
            survey.poses.len(),
            test.poses.len(),
            a.sim_sigma,
            truth,
            radio.calibration().model
        )?;
        print_table(&[paper_pub, paper_true, c, knn, s.clone()])?;
        outln!(
            "Cramér–Rao bound (RMSE, same geometry and APs): {:.2} m; ours RMSE / CRB = {:.2}",
            crb_rmse,
            s.rmse_m / crb_rmse
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `wifiloc eval`.
pub fn run(a: EvalArgs) -> anyhow::Result<ExitCode> {
    let solver = Solver::load(&a.solver)?;
    if let Some(k) = a.cv {
        return run_cv(&solver, k, &a);
    }
    if a.simulate {
        return run_sim(&solver, &a);
    }
    let test_path = a.test.clone().context("--test FILE is required")?;
    let test_map = load_map(&test_path)?;
    let mut test = survey_of(&test_map, solver.map.frame());
    if let Some(id) = a.only {
        test.poses.retain(|p| p.id == id);
    }
    if test.poses.is_empty() {
        anyhow::bail!(
            "{}: no fingerprint nodes (osmAG:node:type=fingerprint) to evaluate",
            test_path.display()
        );
    }
    let ap_storage = solver.map.document().node_storage(node_type("AP"));
    let mut fp_storage = solver.survey_storage;
    let knn_db = match (&a.fingerprints, a.method) {
        (Some(p), _) => {
            let m = load_map(p)?;
            fp_storage = Some(m.document().node_storage(node_type("fingerprint")));
            Some(KnnDb::build(
                &survey_of(&m, solver.map.frame()),
                KnnOptions {
                    k: a.knn_k,
                    ..KnnOptions::default()
                },
            ))
        }
        (None, MethodArg::Knn | MethodArg::All) if !solver.survey.poses.is_empty() => {
            Some(KnnDb::build(
                &solver.survey,
                KnnOptions {
                    k: a.knn_k,
                    ..KnnOptions::default()
                },
            ))
        }
        _ => None,
    };
    let mut loc = solver.localizer();
    loc.centroid.k = a.centroid_k;
    let runs: Vec<(String, MethodArg, bool, bool)> = if a.method == MethodArg::All {
        let mut v = vec![
            (
                "paper (oracle floor+building)".to_string(),
                MethodArg::Paper,
                true,
                true,
            ),
            (
                "paper (no hints)".to_string(),
                MethodArg::Paper,
                false,
                false,
            ),
            (
                "centroid (k=4)".to_string(),
                MethodArg::Centroid,
                false,
                false,
            ),
        ];
        if knn_db.is_some() {
            v.push((format!("knn (k={})", a.knn_k), MethodArg::Knn, false, false));
        }
        v.push(("robust (ours)".to_string(), MethodArg::Robust, false, false));
        v
    } else {
        let label = match a.method {
            MethodArg::Paper => match (a.oracle_floor, a.oracle_building) {
                (true, true) => "paper (oracle floor+building)",
                (true, false) => "paper (oracle floor)",
                (false, true) => "paper (oracle building)",
                (false, false) => "paper (no hints)",
            },
            MethodArg::Centroid => "centroid",
            MethodArg::Knn => "knn",
            _ => "robust (ours)",
        };
        vec![(
            label.to_string(),
            a.method,
            a.oracle_floor,
            a.oracle_building,
        )]
    };
    let reference = match &a.reference {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading reference fixes {}", p.display()))?;
            let refs = parse_reference(&text, &p.display().to_string())?;
            let unknown: Vec<i64> = refs
                .iter()
                .map(|r| r.id)
                .filter(|id| !test.poses.iter().any(|q| q.id == *id))
                .collect();
            if !unknown.is_empty() && a.only.is_none() {
                eprintln!(
                    "warning: {}: {} reference fixes are not test points of {} and are ignored (e.g. node {})",
                    p.display(),
                    unknown.len(),
                    test_path.display(),
                    unknown[0]
                );
            }
            let label = a.reference_label.clone().unwrap_or_else(|| {
                format!(
                    "reference: {}",
                    p.file_name().map_or_else(
                        || p.display().to_string(),
                        |f| f.to_string_lossy().into_owned()
                    )
                )
            });
            Some((label, reference_results(&refs, &test, solver.map.frame())))
        }
        None => None,
    };
    let mut summaries = Vec::new();
    if let Some((label, res)) = &reference {
        summaries.push(summarize(label, res));
    }
    let mut last = Vec::new();
    for (label, m, of, ob) in &runs {
        let res = run_method(&solver, &loc, knn_db.as_ref(), &test, *m, *of, *ob)?;
        let mut s = summarize(label, &res);
        s.agreement = reference.as_ref().map(|(_, r)| agreement(&res, r));
        summaries.push(s);
        last = res;
    }
    if let Some(p) = &a.fixes {
        write_jsonl(p, &last)?;
    }
    if a.json {
        if summaries.len() == 1 {
            outln!("{}", serde_json::to_string_pretty(&summaries[0])?)?;
        } else {
            outln!("{}", serde_json::to_string_pretty(&summaries)?)?;
        }
    } else {
        outln!(
            "{} test points from {} against {} ({} APs){}",
            test.poses.len(),
            test_path.display(),
            a.solver.aps.display(),
            solver.index.aps().len(),
            match &a.solver.survey {
                Some(s) => format!(", survey {}", s.display()),
                None => String::new(),
            }
        )?;
        if let Some(db) = &knn_db {
            outln!(
                "knn database: {} fingerprints × {} BSSIDs",
                db.len(),
                db.columns()
            )?;
        }
        outln!(
            "storage: AP map {} AP nodes = {:.1} kB{}",
            ap_storage.0,
            ap_storage.1 as f64 / 1e3,
            match fp_storage {
                Some((n, b)) if n > 0 => format!(
                    "; fingerprints {n} nodes = {:.1} kB ({:.0}× the AP map)",
                    b as f64 / 1e3,
                    b as f64 / ap_storage.1.max(1) as f64
                ),
                _ => String::new(),
            }
        )?;
        print_table(&summaries)?;
    }
    Ok(ExitCode::SUCCESS)
}
