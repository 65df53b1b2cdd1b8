//! `wifiloc map ...`: map inspection.

use anyhow::Context as _;
use osmag::{Map, MapOptions, WarningKind};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Map subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum MapCommand {
    /// Print a summary of an osmAG map.
    Info {
        /// The osmAG (.osm) file.
        file: PathBuf,
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Height of one level in metres.
        #[arg(long, default_value_t = 3.2)]
        floor_height: f64,
    },
}

/// Per-level counts, so a reader sees which floors carry what.
#[derive(Debug, serde::Serialize)]
struct LevelInfo {
    level: i32,
    areas: usize,
    passages: usize,
    walls: usize,
    exterior_walls: usize,
    wall_length_m: f64,
    area_m2: f64,
    aps: usize,
    fingerprints: usize,
    bounds_m: Option<([f64; 2], [f64; 2])>,
}

/// The `--json` object: stable keys other tools (and the CI) read.
#[derive(Debug, serde::Serialize)]
struct Info {
    file: String,
    nodes: usize,
    ways: usize,
    relations: usize,
    levels: Vec<i32>,
    areas: usize,
    passages: usize,
    walls: usize,
    exterior_walls: usize,
    aps: usize,
    learn_aps: usize,
    bssids: usize,
    fingerprints: usize,
    learn_fingerprints: usize,
    readings: usize,
    area_m2: f64,
    origin: [f64; 2],
    floor_height_m: f64,
    warnings: usize,
    warnings_by_kind: BTreeMap<String, usize>,
    per_level: Vec<LevelInfo>,
}

fn summarize(map: &Map, file: &str) -> Info {
    let doc = map.document();
    let mut by_kind: BTreeMap<String, usize> = BTreeMap::new();
    for w in map.warnings() {
        let key = serde_json::to_value(w.kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_else(|| format!("{:?}", w.kind));
        *by_kind.entry(key).or_default() += 1;
    }
    let per_level = map
        .levels()
        .iter()
        .map(|&l| {
            let walls = map.walls_on(l);
            LevelInfo {
                level: l,
                areas: map.areas().iter().filter(|a| a.level == l).count(),
                passages: map.passages().iter().filter(|p| p.level == l).count(),
                walls: walls.len(),
                exterior_walls: walls.iter().filter(|w| w.exterior).count(),
                wall_length_m: walls.iter().map(|w| w.length()).sum(),
                area_m2: map.floor_area_m2_on(l),
                aps: map.access_points().iter().filter(|a| a.level == l).count(),
                fingerprints: map.fingerprints().iter().filter(|f| f.level == l).count(),
                bounds_m: map.bounds(l),
            }
        })
        .collect();
    let (olat, olon) = map.frame().origin();
    Info {
        file: file.to_string(),
        nodes: doc.node_count(),
        ways: doc.way_count(),
        relations: doc.relation_count(),
        levels: map.levels().to_vec(),
        areas: map.areas().len(),
        passages: map.passages().len(),
        walls: map.walls().len(),
        exterior_walls: map.walls().iter().filter(|w| w.exterior).count(),
        aps: map.access_points().len(),
        learn_aps: map.access_points().iter().filter(|a| a.learn).count(),
        bssids: map.access_points().iter().map(|a| a.bssids.len()).sum(),
        fingerprints: map.fingerprints().len(),
        learn_fingerprints: map.fingerprints().iter().filter(|f| f.learn).count(),
        readings: map.fingerprints().iter().map(|f| f.readings.len()).sum(),
        area_m2: map.floor_area_m2(),
        origin: [olat, olon],
        floor_height_m: map.options().floor_height_m,
        warnings: map.warnings().len(),
        warnings_by_kind: by_kind,
        per_level,
    }
}

/// Runs a map subcommand.
pub fn run(cmd: MapCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        MapCommand::Info {
            file,
            json,
            floor_height,
        } => {
            anyhow::ensure!(
                floor_height.is_finite() && floor_height > 0.0,
                "--floor-height must be a positive number of metres, got {floor_height}"
            );
            let opts = MapOptions {
                floor_height_m: floor_height,
            };
            let map = Map::from_file(&file, &opts)?;
            let info = summarize(&map, &file.display().to_string());
            let text = if json {
                let mut s = serde_json::to_string_pretty(&info).context("serialising summary")?;
                s.push('\n');
                s
            } else {
                render_text(&info, &map)
            };
            let mut out = std::io::stdout().lock();
            match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
                // A closed pipe (`| head`) is the reader's choice, not an error.
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                    Err(e).context("writing to stdout")
                }
                _ => Ok(ExitCode::SUCCESS),
            }
        }
    }
}

fn render_text(i: &Info, map: &Map) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "{}", i.file);
    let _ = writeln!(
        o,
        "  elements:     {} nodes, {} ways, {} relations",
        i.nodes, i.ways, i.relations
    );
    let _ = writeln!(
        o,
        "  frame origin: {:.8}, {:.8} (lat, lon); floor height {} m",
        i.origin[0], i.origin[1], i.floor_height_m
    );
    let _ = writeln!(o, "  levels:       {:?}", i.levels);
    let _ = writeln!(
        o,
        "  areas:        {} ({:.0} m² floor area), {} passages",
        i.areas, i.area_m2, i.passages
    );
    let _ = writeln!(
        o,
        "  walls:        {} pieces ({} exterior)",
        i.walls, i.exterior_walls
    );
    let _ = writeln!(
        o,
        "  APs:          {} ({} learn), {} BSSIDs",
        i.aps, i.learn_aps, i.bssids
    );
    let _ = writeln!(
        o,
        "  fingerprints: {} ({} learn), {} readings",
        i.fingerprints, i.learn_fingerprints, i.readings
    );
    for l in &i.per_level {
        let _ = writeln!(
            o,
            "  level {:>3}: {:>4} areas ({:>6.0} m²) {:>4} passages {:>5} walls ({:>4} exterior, {:>7.1} m) {:>3} APs {:>5} fingerprints",
            l.level,
            l.areas,
            l.area_m2,
            l.passages,
            l.walls,
            l.exterior_walls,
            l.wall_length_m,
            l.aps,
            l.fingerprints
        );
    }
    if i.warnings > 0 {
        let _ = writeln!(o, "  warnings:     {}", i.warnings);
        let mut shown: BTreeMap<WarningKind, usize> = BTreeMap::new();
        for w in map.warnings() {
            let n = shown.entry(w.kind).or_default();
            *n += 1;
            if *n <= 3 {
                let _ = writeln!(o, "    {w}");
            } else if *n == 4 {
                let _ = writeln!(o, "    ... more {:?} warnings", w.kind);
            }
        }
    }
    o
}
