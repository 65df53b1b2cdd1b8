//! `wifiloc map-aps`: place every AP heard in a survey and write them into the map.
//!
//! Each placed AP node carries `wifiloc:*` tags on how it was placed (`wifiloc:method`,
//! `wifiloc:poses`, `wifiloc:residual_db`, `wifiloc:cov_m2`, `wifiloc:sigma_m`, ...) and, when
//! the survey cannot tell its level from others, `wifiloc:level_alternatives`: the other
//! levels it fits exactly as well on, `;`-separated ascending (e.g. `1` on an AP put on
//! level 3 but heard only from level 2, which fits level 1 as well). Its `level` is then the
//! documented tie-break's choice (see `locate::apmap`), not evidence; the summary counts these
//! APs (text, and `level_ambiguous` in `--json`, where each placed AP has its
//! `level_alternatives`).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use locate::apeval::{ErrorStats, ap_errors};
use locate::apmap::{
    ApEstimate, ApGroup, MapApsOptions, Mapping, Method, Observation, Skipped,
    estimate_observed_in, group_bssids, observations_all,
};
use locate::calibrate::{Calibration, CalibrationOptions, calibrate};
use locate::geometry::MapGeometry;
use locate::hygiene::{HygieneOptions, HygieneReport, clean};
use locate::model::SignalModel;
use locate::selfcal::{SelfCalOptions, self_calibrate};
use locate::survey::{KnownAp, Survey, known_aps_from_map, survey_from_map};
use osmag::{MacAddr, Map, MapOptions, NewAccessPoint};
use serde::Serialize;
use wifiloc::channels::{
    FrequencyTag, HeardFrequencies, MapChannels, MapPlan, frequency_tag_pairs, frequency_tags,
};

/// Estimator choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// The paper: eq. 6–7 then fixed iterations of eq. 8.
    Paper,
    /// Ours: robust RSSI-domain fit (default).
    Robust,
    /// Eq. 6–7 only (geometry-unaware baseline).
    Trilateration,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Method {
        match m {
            MethodArg::Paper => Method::Paper,
            MethodArg::Robust => Method::Robust,
            MethodArg::Trilateration => Method::Trilateration,
        }
    }
}

/// Arguments of `wifiloc map-aps`.
#[derive(Debug, clap::Args)]
pub struct MapApsArgs {
    /// The survey: an osmAG map with fingerprint nodes (robot poses with RSSI).
    #[arg(long)]
    pub survey: PathBuf,
    /// Where to write the map with the estimated AP nodes (written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Estimator.
    #[arg(long, value_enum, default_value = "robust")]
    pub method: MethodArg,
    /// Signal-model parameters (TOML, as `wifiloc calibrate --save` writes them); otherwise
    /// calibrated from the survey's learn APs, or self-calibrated when it has none.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// APs heard at fewer poses are skipped.
    #[arg(long, default_value_t = 4)]
    pub min_poses: usize,
    /// Floor height, m.
    #[arg(long, default_value_t = 3.2)]
    pub floor_height: f64,
    /// An osmAG file with the true AP positions: prints the AP error of the estimates.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// One JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Leave the survey's fingerprint nodes out of the output: a compact AP map (the online
    /// phase then uses the stored model alone; keep them to let it learn from the survey).
    #[arg(long)]
    pub drop_fingerprints: bool,
}

/// The survey as loaded and cleaned, shared by `calibrate` and `map-aps`.
pub struct LoadedSurvey {
    pub map: Map,
    pub survey: Survey,
    pub hygiene: HygieneReport,
    pub learn: Vec<KnownAp>,
}

/// Loads a survey file and applies the hygiene rules; refuses files with nothing to work on.
pub fn load_survey(path: &Path, floor_height: f64) -> anyhow::Result<LoadedSurvey> {
    let map = Map::from_file(
        path,
        &MapOptions {
            floor_height_m: floor_height,
        },
    )
    .with_context(|| format!("cannot load survey {}", path.display()))?;
    if !map.warnings().is_empty() {
        tracing::info!(
            "{}: {} map warnings (see `wifiloc map info`)",
            path.display(),
            map.warnings().len()
        );
    }
    for w in map.warnings() {
        tracing::debug!("{}: {w:?}", path.display());
    }
    if map.areas().is_empty() {
        bail!(
            "{}: the map has no areas (ways tagged osmAG:type=area), so there is no building to \
             place APs in",
            path.display()
        );
    }
    if map.walls().is_empty() {
        tracing::warn!(
            "{}: the map has no walls; every link counts as line-of-sight and wall attenuation \
             cannot be fitted",
            path.display()
        );
    }
    let raw = survey_from_map(&map);
    if raw.poses.is_empty() {
        bail!(
            "{}: the survey has no fingerprint nodes (osmAG:node:type=fingerprint with \
             osmAG:WiFi:BSSID:k / osmAG:WiFi:RSSI:k tags), so there is nothing to calibrate or \
             map from",
            path.display()
        );
    }
    let (survey, hygiene) = clean(&raw, &HygieneOptions::default());
    if hygiene.readings_out == 0 {
        bail!(
            "{}: all {} readings were rejected by the hygiene rules",
            path.display(),
            hygiene.readings_in
        );
    }
    let learn: Vec<KnownAp> = known_aps_from_map(&map)
        .into_iter()
        .filter(|a| a.learn)
        .collect();
    Ok(LoadedSurvey {
        map,
        survey,
        hygiene,
        learn,
    })
}

/// Where the model came from, for the summary.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// `--params FILE`.
    File(String),
    /// Calibrated from learn APs.
    Calibrated,
    /// Self-calibrated (no learn APs).
    SelfCalibrated,
}

/// Reads `--params`, or calibrates from learn APs, or self-calibrates.
pub fn obtain_model(
    s: &LoadedSurvey,
    params: Option<&Path>,
    floor_height: f64,
) -> anyhow::Result<(SignalModel, Option<Calibration>, ModelSource)> {
    let geom = MapGeometry(&s.map);
    if let Some(p) = params {
        let text = std::fs::read_to_string(p)
            .with_context(|| format!("cannot read parameters {}", p.display()))?;
        let m: SignalModel = toml::from_str(&text).with_context(|| {
            format!(
                "{}: not a signal model (expected TOML with [default] rssi0, n, wall_db)",
                p.display()
            )
        })?;
        return Ok((m, None, ModelSource::File(p.display().to_string())));
    }
    let copts = CalibrationOptions {
        floor_height_m: floor_height,
        ..CalibrationOptions::default()
    };
    if !s.learn.is_empty() {
        let cal = calibrate(&s.survey, &s.learn, &geom, &copts)
            .context("calibration from the learn APs failed")?;
        return Ok((cal.model.clone(), Some(cal), ModelSource::Calibrated));
    }
    tracing::info!("no learn APs in the survey: self-calibrating");
    let mut start = SignalModel::paper();
    start.floor_height_m = floor_height;
    let sc = self_calibrate(
        &s.survey,
        &geom,
        &start,
        &SelfCalOptions {
            calibration: copts,
            ..SelfCalOptions::default()
        },
    )
    .context("self-calibration failed")?;
    Ok((
        sc.calibration.model.clone(),
        Some(sc.calibration),
        ModelSource::SelfCalibrated,
    ))
}

#[derive(Serialize)]
struct PlacedJson {
    bssids: Vec<String>,
    /// Channels its BSSIDs were heard on (written as osmAG:WIFI:Frequency:<MHz> tags).
    freqs_mhz: Vec<u32>,
    lat: f64,
    lon: f64,
    level: i32,
    /// Other levels it fits exactly as well on (the `wifiloc:level_alternatives` tag).
    level_alternatives: Vec<i32>,
    sigma_m: Option<f64>,
    poses: usize,
    residual_db: f64,
}

#[derive(Serialize)]
struct SkippedJson {
    bssids: Vec<String>,
    reason: String,
}

#[derive(Serialize)]
struct Summary<'a> {
    survey: String,
    out: String,
    method: &'static str,
    model_source: ModelSource,
    model: &'a SignalModel,
    calibration: Option<&'a Calibration>,
    hygiene: HygieneReport,
    placed: Vec<PlacedJson>,
    skipped: Vec<SkippedJson>,
    skipped_by_reason: BTreeMap<String, usize>,
    /// Placed APs whose level is a tie-break (they carry `wifiloc:level_alternatives`).
    level_ambiguous: usize,
    seconds: f64,
    truth_error_m: Option<ErrorStats>,
}

fn reason_kind(s: &Skipped) -> String {
    match s.reason {
        locate::apmap::SkipReason::TooFewPoses { .. } => "too few poses".into(),
        locate::apmap::SkipReason::NoLevel { .. } => "no such level".into(),
        locate::apmap::SkipReason::NoSolution => "no solution".into(),
    }
}

/// Maps all groups, on `jobs` threads, with a progress bar when stderr is a terminal.
fn run_mapping(
    s: &LoadedSurvey,
    model: &SignalModel,
    opts: &MapApsOptions,
    jobs: usize,
    bar: bool,
) -> Mapping {
    let geom = MapGeometry(&s.map);
    let declared: Vec<Vec<MacAddr>> = known_aps_from_map(&s.map)
        .iter()
        .map(|a| a.bssids.iter().map(|b| b.0).collect())
        .collect();
    let exclude: Vec<MacAddr> = s
        .learn
        .iter()
        .flat_map(|a| a.bssids.iter().map(|b| b.0))
        .collect();
    let groups = group_bssids(&s.survey, &declared, &exclude, &opts.grouping);
    let pb = if bar {
        let pb = indicatif::ProgressBar::new(groups.len() as u64);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} APs ({eta})")
        {
            pb.set_style(style);
        }
        pb.set_message("placing");
        Some(pb)
    } else {
        None
    };
    let all = observations_all(&s.survey, &groups);
    let work: Vec<(&ApGroup, &Vec<Observation>)> = groups.iter().zip(&all).collect();
    let jobs = jobs.clamp(1, groups.len().max(1));
    // Interleaved chunks, so each thread gets a similar mix of big and small APs.
    let parts: Vec<Vec<(&ApGroup, &Vec<Observation>)>> = (0..jobs)
        .map(|j| work.iter().skip(j).step_by(jobs).copied().collect())
        .collect();
    let results: Vec<Vec<Result<ApEstimate, Skipped>>> = std::thread::scope(|sc| {
        let handles: Vec<_> = parts
            .iter()
            .map(|part| {
                let pb = pb.clone();
                let geom = &geom;
                let poses = &s.survey.poses[..];
                sc.spawn(move || {
                    part.iter()
                        .map(|(g, obs)| {
                            let r = estimate_observed_in(g, obs, poses, model, geom, opts).map_err(
                                |reason| Skipped {
                                    group: (*g).clone(),
                                    reason,
                                },
                            );
                            if let Some(pb) = &pb {
                                pb.inc(1);
                            }
                            r
                        })
                        .collect()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect()
    });
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    let mut m = Mapping::default();
    for r in results.into_iter().flatten() {
        match r {
            Ok(e) => m.placed.push(e),
            Err(s) => m.skipped.push(s),
        }
    }
    m
}

/// Tag naming the other levels a placed AP fits equally well on (see the module docs), so a
/// reader of the map knows its level was a tie-break.
pub const LEVEL_ALTERNATIVES_TAG: &str = "wifiloc:level_alternatives";

fn ap_tags(e: &ApEstimate, model: &SignalModel) -> Vec<(String, String)> {
    use locate::model::tags;
    let p = model.for_band(e.group.bssids.first().and_then(|b| b.1));
    let mut t = vec![
        ("wifiloc:method".to_string(), e.method.name().to_string()),
        ("wifiloc:poses".to_string(), e.poses.to_string()),
        (
            "wifiloc:residual_db".to_string(),
            format!("{:.2}", e.residual_db),
        ),
        (tags::RSSI0.to_string(), format!("{:.3}", p.rssi0)),
        (tags::N.to_string(), format!("{:.4}", p.n)),
        (tags::WALL_DB.to_string(), format!("{:.3}", p.wall_db)),
        (tags::FLOOR_DB.to_string(), format!("{:.3}", p.floor_db)),
    ];
    if let Some([xx, xy, yy]) = e.cov {
        t.push((
            "wifiloc:cov_m2".to_string(),
            format!("{xx:.4} {xy:.4} {yy:.4}"),
        ));
    }
    if !e.level_alternatives.is_empty() {
        let l: Vec<String> = e.level_alternatives.iter().map(i32::to_string).collect();
        t.push((LEVEL_ALTERNATIVES_TAG.to_string(), l.join(";")));
    }
    if let Some(s) = e.sigma_m() {
        t.push(("wifiloc:sigma_m".to_string(), format!("{s:.2}")));
    }
    if !e.offsets_db.is_empty() {
        let o: Vec<String> = e.offsets_db.iter().map(|v| format!("{v:.2}")).collect();
        t.push(("wifiloc:tx_offset_db".to_string(), o.join(" ")));
    }
    t
}

/// Adds `osmAG:WIFI:Frequency:<MHz>` tags to the AP nodes the output keeps from the survey
/// (learn APs) that have no channel tags yet, from the frequencies the survey heard them at.
/// Returns the new map and how many nodes were tagged.
fn tag_kept_aps(map: Map, heard: &HeardFrequencies) -> anyhow::Result<(Map, usize)> {
    let mut doc = map.document().clone();
    let mut tagged = 0;
    for ap in map.access_points() {
        if ap.tags.iter().any(|(k, _)| k == "wifiloc:method") {
            continue; // placed by this run: tagged when it was made
        }
        let has_channels = frequency_tags(&ap.tags)
            .iter()
            .any(|t| matches!(t, FrequencyTag::Channel(_)));
        let f = heard.of(ap.bssids.iter().map(|b| b.0));
        if has_channels || f.is_empty() {
            continue;
        }
        let Some(mut node) = doc
            .elements_named("node")
            .find(|e| e.attr("id").and_then(|s| s.trim().parse::<i64>().ok()) == Some(ap.node_id))
            .cloned()
        else {
            bail!(
                "AP node {} is in the map's view but not in its document",
                ap.node_id
            );
        };
        for (k, v) in frequency_tag_pairs(&f) {
            node.push_tag(&k, &v);
        }
        doc.replace_node(ap.node_id, node);
        tagged += 1;
    }
    if tagged == 0 {
        return Ok((map, 0));
    }
    let out = Map::from_document(doc, map.source_name(), map.options())?;
    Ok((out, tagged))
}

/// Runs `wifiloc map-aps`.
pub fn run(a: MapApsArgs) -> anyhow::Result<ExitCode> {
    let t0 = Instant::now();
    let s = load_survey(&a.survey, a.floor_height)?;
    let (model, cal, source) = obtain_model(&s, a.params.as_deref(), a.floor_height)?;
    let opts = MapApsOptions {
        method: a.method.into(),
        min_poses: a.min_poses,
        ..MapApsOptions::default()
    };
    let jobs = a.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let bar = !a.json && std::io::stderr().is_terminal();
    let mut mapping = run_mapping(&s, &model, &opts, jobs, bar);
    mapping
        .placed
        .sort_by(|x, y| x.group.bssids.cmp(&y.group.bssids));
    if mapping.placed.is_empty() {
        bail!(
            "{}: no AP could be placed ({} skipped: {}); nothing written to {}",
            a.survey.display(),
            mapping.skipped.len(),
            mapping
                .skipped
                .first()
                .map(|s| s.reason.to_string())
                .unwrap_or_else(|| "no BSSID heard apart from the learn APs".into()),
            a.out.display()
        );
    }
    let frame = s.map.frame();
    // The channels each AP was heard on, so the daemon's `channels = "map"` can scan only
    // those even when the fingerprints are dropped. Raw fingerprints, not the cleaned survey:
    // a reading the hygiene rules refuse still shows on which channel the BSSID transmits.
    let heard = HeardFrequencies::from_fingerprints(s.map.fingerprints());
    let freqs: Vec<_> = mapping
        .placed
        .iter()
        .map(|e| heard.of(e.group.bssids.iter().map(|b| b.0)))
        .collect();
    let new: Vec<NewAccessPoint> = mapping
        .placed
        .iter()
        .zip(&freqs)
        .map(|(e, f)| {
            let (lat, lon) = frame.to_wgs84(e.xy);
            let mut extra_tags = ap_tags(e, &model);
            extra_tags.extend(frequency_tag_pairs(f));
            NewAccessPoint {
                lat,
                lon,
                level: e.level,
                bssids: e.group.bssids.clone(),
                name: None,
                extra_tags,
            }
        })
        .collect();
    let out_map = s
        .map
        .with_access_points(&new, true)
        .with_context(|| format!("cannot add the APs to {}", a.survey.display()))?;
    let (mut out_map, learn_tagged) = tag_kept_aps(out_map, &heard)
        .with_context(|| format!("cannot tag the kept APs of {}", a.survey.display()))?;
    let untagged = freqs.iter().filter(|f| f.is_empty()).count();
    if untagged > 0 {
        tracing::warn!(
            "{untagged} placed APs were heard without any frequency: no channel tags for them, so a \
             daemon with channels = \"map\" will scan every channel"
        );
    }
    if a.drop_fingerprints {
        out_map = out_map
            .without_fingerprints()
            .with_context(|| format!("cannot drop the fingerprints of {}", a.survey.display()))?;
    }
    out_map
        .write_atomic(&a.out)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    let truth_error = match &a.truth {
        Some(p) => {
            let tm = Map::from_file(
                p,
                &MapOptions {
                    floor_height_m: a.floor_height,
                },
            )
            .with_context(|| format!("cannot load truth {}", p.display()))?;
            // Truth positions in the survey's frame.
            let truth: Vec<KnownAp> = known_aps_from_map(&tm)
                .into_iter()
                .map(|mut k| {
                    if let Some(ap) = tm.access_points().iter().find(|x| x.node_id == k.id) {
                        k.xy = s.map.frame().to_local(ap.lat, ap.lon);
                    }
                    k
                })
                .collect();
            let errs = ap_errors(&mapping.placed, &truth, &MapGeometry(&s.map));
            Some(ErrorStats::of(&errs))
        }
        None => None,
    };
    let mut by_reason: BTreeMap<String, usize> = BTreeMap::new();
    for sk in &mapping.skipped {
        *by_reason.entry(reason_kind(sk)).or_default() += 1;
    }
    let level_ambiguous = mapping
        .placed
        .iter()
        .filter(|e| !e.level_alternatives.is_empty())
        .count();
    let secs = t0.elapsed().as_secs_f64();
    if a.json {
        let summary = Summary {
            survey: a.survey.display().to_string(),
            out: a.out.display().to_string(),
            method: Method::from(a.method).name(),
            model_source: source,
            model: &model,
            calibration: cal.as_ref(),
            hygiene: s.hygiene,
            placed: mapping
                .placed
                .iter()
                .zip(&new)
                .zip(&freqs)
                .map(|((e, n), f)| PlacedJson {
                    bssids: e.group.bssids.iter().map(|b| b.0.to_string()).collect(),
                    freqs_mhz: f.iter().copied().collect(),
                    lat: n.lat,
                    lon: n.lon,
                    level: e.level,
                    level_alternatives: e.level_alternatives.clone(),
                    sigma_m: e.sigma_m(),
                    poses: e.poses,
                    residual_db: e.residual_db,
                })
                .collect(),
            skipped: mapping
                .skipped
                .iter()
                .map(|sk| SkippedJson {
                    bssids: sk.group.bssids.iter().map(|b| b.0.to_string()).collect(),
                    reason: sk.reason.to_string(),
                })
                .collect(),
            skipped_by_reason: by_reason,
            level_ambiguous,
            seconds: secs,
            truth_error_m: truth_error,
        };
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let d = &model.default;
        println!(
            "model ({}): RSSI0 {:.2} dBm, n {:.3}, wall {:.2} dB, floor {:.2} dB, σ {:.2} dB",
            match &source {
                ModelSource::File(f) => format!("from {f}"),
                ModelSource::Calibrated => format!("calibrated on {} learn APs", s.learn.len()),
                ModelSource::SelfCalibrated => "self-calibrated".into(),
            },
            d.rssi0,
            d.n,
            d.wall_db,
            d.floor_db,
            d.sigma_db
        );
        println!(
            "hygiene: {} of {} readings removed ({} too strong, {} below noise floor, {} \
             contaminated averages, {} duplicates merged)",
            s.hygiene.removed(),
            s.hygiene.readings_in,
            s.hygiene.too_strong,
            s.hygiene.below_noise_floor,
            s.hygiene.contaminated_average,
            s.hygiene.duplicates_merged
        );
        println!(
            "placed {} APs ({} BSSIDs) with method {}; skipped {}",
            mapping.placed.len(),
            mapping
                .placed
                .iter()
                .map(|e| e.group.bssids.len())
                .sum::<usize>(),
            Method::from(a.method).name(),
            mapping.skipped.len()
        );
        for (r, n) in &by_reason {
            println!("  skipped ({r}): {n}");
        }
        if level_ambiguous > 0 {
            println!(
                "levels: {level_ambiguous} placed APs fit another level equally well (the survey \
                 cannot tell them apart; level chosen by tie-break, others tagged \
                 {LEVEL_ALTERNATIVES_TAG})"
            );
        }
        println!(
            "channels: {} placed APs tagged with the channels they were heard on ({} without a \
             frequency){}; a daemon with channels = \"map\" scans {}",
            freqs.len() - untagged,
            untagged,
            if learn_tagged > 0 {
                format!(", plus {learn_tagged} kept learn APs")
            } else {
                String::new()
            },
            match MapChannels::derive(&out_map, None).plan() {
                MapPlan::Limited(f, _) => format!(
                    "{} channels: {} MHz",
                    f.len(),
                    f.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
                ),
                MapPlan::Full(why) => format!("every channel: {why}"),
            }
        );
        if let Some(t) = truth_error {
            println!(
                "AP error vs truth: n {} mean {:.2} m, std {:.2}, p95 {:.2}, max {:.2}",
                t.n, t.mean, t.std, t.p95, t.max
            );
        }
        println!("wrote {} in {:.2} s", a.out.display(), secs);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn placed(level_alternatives: Vec<i32>) -> ApEstimate {
        let m: MacAddr = "02:00:00:00:00:01".parse().unwrap();
        ApEstimate {
            group: ApGroup {
                bssids: vec![(m, None)],
                radios: vec![m],
            },
            xy: [1.0, 2.0],
            z: 3.2,
            level: 1,
            level_alternatives,
            cov: Some([1.0, 0.0, 1.0]),
            offsets_db: Vec::new(),
            observations: 10,
            poses: 10,
            residual_db: 4.0,
            method: Method::Robust,
        }
    }

    fn alternatives_tag(e: &ApEstimate) -> Vec<String> {
        ap_tags(e, &SignalModel::paper())
            .into_iter()
            .filter(|(k, _)| k == LEVEL_ALTERNATIVES_TAG)
            .map(|(_, v)| v)
            .collect()
    }

    #[test]
    fn tied_levels_are_written_as_one_tag_and_an_unambiguous_level_gets_none() {
        assert_eq!(
            alternatives_tag(&placed(vec![0, 2])),
            vec!["0;2".to_string()]
        );
        assert_eq!(alternatives_tag(&placed(vec![3])), vec!["3".to_string()]);
        assert!(alternatives_tag(&placed(Vec::new())).is_empty());
        // The other wifiloc:* tags are still there.
        let t = ap_tags(&placed(vec![3]), &SignalModel::paper());
        assert!(t.iter().any(|(k, _)| k == "wifiloc:cov_m2"));
    }
}
