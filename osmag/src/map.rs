//! [`Map`]: a loaded osmAG file with its typed views, walls and spatial indexes.

use crate::band::Band;
use crate::doc::{Document, Element};
use crate::error::{MapError, MapWarning};
use crate::frame::LocalFrame;
use crate::geom;
use crate::mac::MacAddr;
use crate::read::{decode_utf8, parse_document};
use crate::views::{self, AccessPoint, Area, AreaType, Fingerprint, Passage};
use crate::walls::{self, EXTERIOR_PROBE_M, Wall, WallId};
use parry2d_f64::bounding_volume::Aabb;
use parry2d_f64::math::Vector;
use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};
use std::io::Write as _;
use std::path::Path;

/// Load-time settings that change derived geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct MapOptions {
    /// Height of one level in metres (`level_z = level × floor_height_m`); the paper uses 3.2.
    pub floor_height_m: f64,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            floor_height_m: 3.2,
        }
    }
}

/// An AP to add to a map (positions come from AP mapping or a survey).
#[derive(Debug, Clone, PartialEq)]
pub struct NewAccessPoint {
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// Level (written as `osmAG:WiFi:AP:level`).
    pub level: i32,
    /// BSSIDs with band; banded ones are written as `osmAG:WiFi:BSSID:<band>:<k>`, the others
    /// as `osmAG:WiFi:BSSID:<k>`.
    pub bssids: Vec<(MacAddr, Option<Band>)>,
    /// `osmAG:WiFi:AP:name`.
    pub name: Option<String>,
    /// Further tags, appended verbatim (e.g. fit quality).
    pub extra_tags: Vec<(String, String)>,
}

/// A Bvh over segments or boxes plus what each leaf is.
#[derive(Clone)]
struct Index {
    bvh: Option<Bvh>,
}

impl Index {
    fn new(boxes: &[([f64; 2], [f64; 2])]) -> Index {
        if boxes.is_empty() {
            return Index { bvh: None };
        }
        let aabbs: Vec<Aabb> = boxes
            .iter()
            .map(|(lo, hi)| {
                // Inflate a hair so slab-test rounding can never prune an exact touch.
                let e = 1e-9
                    * (1.0
                        + lo[0]
                            .abs()
                            .max(lo[1].abs())
                            .max(hi[0].abs())
                            .max(hi[1].abs()));
                Aabb::new(
                    Vector::new(lo[0] - e, lo[1] - e),
                    Vector::new(hi[0] + e, hi[1] + e),
                )
            })
            .collect();
        Index {
            bvh: Some(Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs)),
        }
    }

    /// Calls `f` with every leaf whose box the segment a→b touches.
    fn segment(&self, a: [f64; 2], b: [f64; 2], mut f: impl FnMut(usize)) {
        if let Some(bvh) = &self.bvh {
            let probe = geom::SegmentProbe::new(a, b);
            for leaf in bvh.leaves(|node| {
                let (lo, hi) = (node.mins(), node.maxs());
                probe.hits_box([lo.x, lo.y], [hi.x, hi.y])
            }) {
                f(leaf as usize);
            }
        }
    }

    /// Calls `f` with every leaf whose box contains `p`.
    fn point(&self, p: [f64; 2], mut f: impl FnMut(usize)) {
        if let Some(bvh) = &self.bvh {
            for leaf in bvh.leaves(|node| {
                let (lo, hi) = (node.mins(), node.maxs());
                p[0] >= lo.x && p[0] <= hi.x && p[1] >= lo.y && p[1] <= hi.y
            }) {
                f(leaf as usize);
            }
        }
    }
}

/// Per-level geometry and indexes.
#[derive(Clone)]
struct LevelData {
    level: i32,
    /// Range of this level's walls in `Map::walls`.
    walls: std::ops::Range<usize>,
    wall_index: Index,
    /// Indices into `Map::areas` of the valid areas on this level (point-query candidates).
    areas: Vec<usize>,
    area_index: Index,
    bounds: Option<([f64; 2], [f64; 2])>,
}

/// A loaded osmAG map: the raw document plus typed views, walls and indexes; immutable.
#[derive(Clone)]
pub struct Map {
    doc: Document,
    source: String,
    opts: MapOptions,
    frame: LocalFrame,
    levels: Vec<i32>,
    areas: Vec<Area>,
    passages: Vec<Passage>,
    aps: Vec<AccessPoint>,
    fingerprints: Vec<Fingerprint>,
    walls: Vec<Wall>,
    level_data: Vec<LevelData>,
    warnings: Vec<MapWarning>,
    foreign_frame: bool,
}

impl std::fmt::Debug for Map {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Map")
            .field("source", &self.source)
            .field("levels", &self.levels)
            .field("areas", &self.areas.len())
            .field("walls", &self.walls.len())
            .field("aps", &self.aps.len())
            .field("fingerprints", &self.fingerprints.len())
            .finish()
    }
}

fn bbox(points: impl IntoIterator<Item = [f64; 2]>) -> Option<([f64; 2], [f64; 2])> {
    let mut it = points.into_iter();
    let first = it.next()?;
    let (mut lo, mut hi) = (first, first);
    for p in it {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    Some((lo, hi))
}

impl Map {
    /// Reads and loads a file; errors name the file.
    pub fn from_file(path: &Path, opts: &MapOptions) -> Result<Map, MapError> {
        let bytes = std::fs::read(path).map_err(|error| MapError::Io {
            path: path.to_path_buf(),
            action: "reading",
            error,
        })?;
        let name = path.display().to_string();
        let text = decode_utf8(&bytes, &name)?;
        Map::from_xml(text, &name, opts)
    }

    /// Loads from XML text; `source_name` labels error messages.
    pub fn from_xml(xml: &str, source_name: &str, opts: &MapOptions) -> Result<Map, MapError> {
        let doc = parse_document(xml, source_name)?;
        Map::from_document(doc, source_name, opts)
    }

    /// Like [`Map::from_file`], but expresses every `xy` in `frame` (e.g. the AP map's), so
    /// positions from two files of the same building can be compared directly.
    pub fn from_file_in_frame(
        path: &Path,
        opts: &MapOptions,
        frame: LocalFrame,
    ) -> Result<Map, MapError> {
        let bytes = std::fs::read(path).map_err(|error| MapError::Io {
            path: path.to_path_buf(),
            action: "reading",
            error,
        })?;
        let name = path.display().to_string();
        let text = decode_utf8(&bytes, &name)?;
        let doc = parse_document(text, &name)?;
        Map::build(doc, &name, opts, Some(frame))
    }

    /// Derives all views from a document (after parsing or editing).
    pub fn from_document(
        doc: Document,
        source_name: &str,
        opts: &MapOptions,
    ) -> Result<Map, MapError> {
        Map::build(doc, source_name, opts, None)
    }

    /// Whether the frame was given by the caller rather than derived from this map's areas.
    pub fn frame_is_foreign(&self) -> bool {
        self.foreign_frame
    }

    fn rebuild(&self, doc: Document) -> Result<Map, MapError> {
        let frame = self.foreign_frame.then_some(self.frame);
        Map::build(doc, &self.source, &self.opts, frame)
    }

    fn build(
        doc: Document,
        source_name: &str,
        opts: &MapOptions,
        forced_frame: Option<LocalFrame>,
    ) -> Result<Map, MapError> {
        let file = source_name;
        if doc.node_count() == 0 && doc.way_count() == 0 {
            return Err(MapError::Empty {
                file: file.to_string(),
            });
        }
        let mut warnings = Vec::new();
        let nodes = views::collect_nodes(&doc, file, &mut warnings)?;
        let ways = views::collect_ways(&doc, &nodes, file)?;

        // Frame origin: centre of the lat/lon bounding box of the nodes of area ways only.
        let mut lat = (f64::INFINITY, f64::NEG_INFINITY);
        let mut lon = (f64::INFINITY, f64::NEG_INFINITY);
        for w in ways
            .iter()
            .filter(|w| !views::is_deleted(w.elem) && views::is_area_way(w.elem))
        {
            for id in &w.nodes {
                if let Some(n) = nodes.get(id) {
                    lat = (lat.0.min(n.lat), lat.1.max(n.lat));
                    lon = (lon.0.min(n.lon), lon.1.max(n.lon));
                }
            }
        }
        if !lat.0.is_finite() {
            return Err(MapError::NoAreas {
                file: file.to_string(),
            });
        }
        let frame = forced_frame
            .unwrap_or_else(|| LocalFrame::new((lat.0 + lat.1) / 2.0, (lon.0 + lon.1) / 2.0));

        let areas = views::build_areas(&ways, &nodes, &frame, &mut warnings);
        if !areas.iter().any(|a| a.polygon.len() >= 3) {
            return Err(MapError::NoAreas {
                file: file.to_string(),
            });
        }
        let passages = views::build_passages(&ways, &nodes, &frame, &mut warnings);
        let (aps, fingerprints) = views::build_wifi_nodes(&doc, &frame, &mut warnings);
        drop(ways);

        let mut levels: Vec<i32> = areas.iter().map(|a| a.level).collect();
        levels.sort_unstable();
        levels.dedup();

        let mut walls: Vec<Wall> = Vec::new();
        let mut level_data = Vec::with_capacity(levels.len());
        for &level in &levels {
            let lv_areas: Vec<&Area> = areas.iter().filter(|a| a.level == level).collect();
            let lv_pass: Vec<&Passage> = passages.iter().filter(|p| p.level == level).collect();
            let pieces = walls::build_level_walls(&lv_areas, &lv_pass, &mut warnings);
            let start = walls.len();
            for p in pieces {
                walls.push(Wall {
                    id: WallId(walls.len() as u32),
                    level,
                    a: p.a,
                    b: p.b,
                    areas: p.areas,
                    exterior: false,
                });
            }
            let range = start..walls.len();
            let wall_boxes: Vec<_> = walls[range.clone()]
                .iter()
                .map(|w| {
                    (
                        [w.a[0].min(w.b[0]), w.a[1].min(w.b[1])],
                        [w.a[0].max(w.b[0]), w.a[1].max(w.b[1])],
                    )
                })
                .collect();
            let valid: Vec<usize> = areas
                .iter()
                .enumerate()
                .filter(|(_, a)| a.level == level && a.valid)
                .map(|(i, _)| i)
                .collect();
            let area_boxes: Vec<_> = valid
                .iter()
                .filter_map(|&i| bbox(areas[i].polygon.iter().copied()))
                .collect();
            let bounds = bbox(
                lv_areas
                    .iter()
                    .flat_map(|a| a.polygon.iter().copied())
                    .filter(|p| p[0].is_finite() && p[1].is_finite()),
            );
            level_data.push(LevelData {
                level,
                walls: range,
                wall_index: Index::new(&wall_boxes),
                areas: valid,
                area_index: Index::new(&area_boxes),
                bounds,
            });
        }
        let mut map = Map {
            doc,
            source: source_name.to_string(),
            opts: opts.clone(),
            frame,
            levels,
            areas,
            passages,
            aps,
            fingerprints,
            walls,
            level_data,
            warnings,
            foreign_frame: forced_frame.is_some(),
        };
        // Exterior flags need the area index, so they are set after it exists.
        let flags: Vec<bool> = map
            .walls
            .iter()
            .map(|w| {
                let m = geom::lerp(w.a, w.b, 0.5);
                let len = w.length().max(1e-12);
                let n = [-(w.b[1] - w.a[1]) / len, (w.b[0] - w.a[0]) / len];
                let d = EXTERIOR_PROBE_M;
                let left = [m[0] + n[0] * d, m[1] + n[1] * d];
                let right = [m[0] - n[0] * d, m[1] - n[1] * d];
                !(map.is_indoors(w.level, left) && map.is_indoors(w.level, right))
            })
            .collect();
        for (w, f) in map.walls.iter_mut().zip(flags) {
            w.exterior = f;
        }
        Ok(map)
    }

    fn level_data(&self, level: i32) -> Option<&LevelData> {
        self.level_data
            .binary_search_by_key(&level, |l| l.level)
            .ok()
            .map(|i| &self.level_data[i])
    }

    /// The metric frame all `xy` values of this map are in.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// Levels that have areas, ascending.
    pub fn levels(&self) -> &[i32] {
        &self.levels
    }

    /// Height of a level's floor in metres (`level × floor_height`).
    pub fn level_z(&self, level: i32) -> f64 {
        f64::from(level) * self.opts.floor_height_m
    }

    /// The options the map was loaded with.
    pub fn options(&self) -> &MapOptions {
        &self.opts
    }

    /// The name used in messages (usually the file path).
    pub fn source_name(&self) -> &str {
        &self.source
    }

    /// All areas (every level), in document order.
    pub fn areas(&self) -> &[Area] {
        &self.areas
    }

    /// All passages (doors), in document order.
    pub fn passages(&self) -> &[Passage] {
        &self.passages
    }

    /// All walls, grouped by ascending level; `walls()[id.0]` is the wall with that id.
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }

    /// The walls of one level (empty for an unknown level).
    pub fn walls_on(&self, level: i32) -> &[Wall] {
        match self.level_data(level) {
            Some(l) => &self.walls[l.walls.clone()],
            None => &[],
        }
    }

    /// The wall with this id.
    pub fn wall(&self, id: WallId) -> Option<&Wall> {
        self.walls.get(id.0 as usize)
    }

    /// Number of walls the straight segment a→b crosses on `level` (Bvh-accelerated).
    ///
    /// Each wall piece counts at most once; see [`crate::geom::crosses`] for how touching and
    /// grazing count. Unknown levels have no walls.
    pub fn crossings(&self, level: i32, a: [f64; 2], b: [f64; 2]) -> usize {
        let mut n = 0;
        self.visit_crossed(level, a, b, |_| n += 1);
        n
    }

    /// The walls a→b crosses on `level`, ascending by id (for plots and debugging).
    pub fn crossed_walls(&self, level: i32, a: [f64; 2], b: [f64; 2]) -> Vec<WallId> {
        let mut v = Vec::new();
        self.visit_crossed(level, a, b, |id| v.push(id));
        v.sort_unstable();
        v
    }

    fn visit_crossed(&self, level: i32, a: [f64; 2], b: [f64; 2], mut f: impl FnMut(WallId)) {
        let Some(l) = self.level_data(level) else {
            return;
        };
        if !(a[0].is_finite() && a[1].is_finite() && b[0].is_finite() && b[1].is_finite()) {
            return;
        }
        let walls = &self.walls[l.walls.clone()];
        l.wall_index.segment(a, b, |i| {
            if let Some(w) = walls.get(i)
                && geom::crosses(a, b, w.a, w.b)
            {
                f(w.id);
            }
        });
    }

    /// Reference implementation of [`Map::crossings`] testing every wall (tests, benches).
    pub fn crossings_brute_force(&self, level: i32, a: [f64; 2], b: [f64; 2]) -> usize {
        self.walls_on(level)
            .iter()
            .filter(|w| geom::crosses(a, b, w.a, w.b))
            .count()
    }

    /// The innermost area containing `p` on `level`: smallest area wins, so rooms come before
    /// the outlines that contain them (ties: non-structure first, then lower way id).
    pub fn area_at(&self, level: i32, p: [f64; 2]) -> Option<&Area> {
        let l = self.level_data(level)?;
        let mut best: Option<&Area> = None;
        l.area_index.point(p, |i| {
            let Some(&ai) = l.areas.get(i) else { return };
            let a = &self.areas[ai];
            if !a.contains(p) {
                return;
            }
            let better = match best {
                None => true,
                Some(b) => {
                    let key = |x: &Area| {
                        (
                            x.area_m2,
                            matches!(x.area_type, AreaType::Structure),
                            x.way_id,
                        )
                    };
                    let (ka, kb) = (key(a), key(b));
                    ka.0 < kb.0 || (ka.0 == kb.0 && (ka.1, ka.2) < (kb.1, kb.2))
                }
            };
            if better {
                best = Some(a);
            }
        });
        best
    }

    /// Whether `p` lies inside any (valid) area of `level`.
    pub fn is_indoors(&self, level: i32, p: [f64; 2]) -> bool {
        let Some(l) = self.level_data(level) else {
            return false;
        };
        let mut inside = false;
        l.area_index.point(p, |i| {
            if !inside && let Some(&ai) = l.areas.get(i) {
                inside = self.areas[ai].contains(p);
            }
        });
        inside
    }

    /// Bounding box (min, max) of all area vertices on `level`.
    pub fn bounds(&self, level: i32) -> Option<([f64; 2], [f64; 2])> {
        self.level_data(level).and_then(|l| l.bounds)
    }

    /// All AP nodes with a level.
    pub fn access_points(&self) -> &[AccessPoint] {
        &self.aps
    }

    /// All fingerprint nodes with a floor.
    pub fn fingerprints(&self) -> &[Fingerprint] {
        &self.fingerprints
    }

    /// Everything odd found while loading, with how it was handled.
    pub fn warnings(&self) -> &[MapWarning] {
        &self.warnings
    }

    /// The raw lossless document.
    pub fn document(&self) -> &Document {
        &self.doc
    }

    /// Sum of the areas of the top-level spaces (areas not inside a parent area of the map),
    /// i.e. floor area without double-counting rooms inside outlines.
    pub fn floor_area_m2(&self) -> f64 {
        self.levels.iter().map(|&l| self.floor_area_m2_on(l)).sum()
    }

    /// [`Map::floor_area_m2`] restricted to one level.
    pub fn floor_area_m2_on(&self, level: i32) -> f64 {
        self.areas
            .iter()
            .filter(|a| a.level == level && a.parent_index.is_none())
            .map(|a| a.area_m2)
            .sum()
    }

    /// A new map with `aps` added as AP nodes; with `replace_existing_non_learn`, AP nodes not
    /// marked `osmAG:WiFi:AP:learn` are removed first (learn APs are surveyed truth and stay).
    pub fn with_access_points(
        &self,
        aps: &[NewAccessPoint],
        replace_existing_non_learn: bool,
    ) -> Result<Map, MapError> {
        let mut doc = self.doc.clone();
        if replace_existing_non_learn {
            let referenced = self.referenced_nodes();
            let mut refused = None;
            doc.remove_nodes_where(|e| {
                let is_ap = e
                    .tag("osmAG:node:type")
                    .is_some_and(|t| t.trim().eq_ignore_ascii_case("ap"));
                let learn = views::truthy(e.tag("osmAG:WiFi:AP:learn"));
                let id = e.attr("id").and_then(|s| s.trim().parse::<i64>().ok());
                if is_ap && !learn {
                    if let Some(id) = id
                        && referenced.contains(&id)
                    {
                        refused = Some(id);
                        return false;
                    }
                    return true;
                }
                false
            });
            if let Some(id) = refused {
                return Err(MapError::Edit {
                    file: self.source.clone(),
                    message: format!("AP node {id} is used by a way, so it cannot be removed"),
                });
            }
        }
        let mut next_id = doc.min_id().min(0) - 1;
        for ap in aps {
            let ok_lat = ap.lat.is_finite() && ap.lat.abs() <= 90.0;
            let ok_lon = ap.lon.is_finite() && ap.lon.abs() <= 180.0;
            if !(ok_lat && ok_lon) {
                return Err(MapError::Edit {
                    file: self.source.clone(),
                    message: format!("new AP has invalid position lat={} lon={}", ap.lat, ap.lon),
                });
            }
            doc.insert_node(new_ap_element(next_id, ap));
            next_id -= 1;
        }
        self.rebuild(doc)
    }

    /// A new map without the AP nodes `node_ids`; refuses ids that are not AP nodes (or are
    /// used by a way), so a typo cannot delete building geometry.
    pub fn without_access_points(&self, node_ids: &[i64]) -> Result<Map, MapError> {
        for id in node_ids {
            if !self.aps.iter().any(|a| a.node_id == *id) {
                return Err(MapError::Edit {
                    file: self.source.clone(),
                    message: format!("node {id} is not an access point of this map"),
                });
            }
        }
        let referenced = self.referenced_nodes();
        if let Some(id) = node_ids.iter().find(|id| referenced.contains(id)) {
            return Err(MapError::Edit {
                file: self.source.clone(),
                message: format!("AP node {id} is used by a way, so it cannot be removed"),
            });
        }
        let mut doc = self.doc.clone();
        doc.remove_nodes_where(|e| {
            let is_ap = e
                .tag("osmAG:node:type")
                .is_some_and(|t| t.trim().eq_ignore_ascii_case("ap"));
            is_ap
                && e.attr("id")
                    .and_then(|s| s.trim().parse::<i64>().ok())
                    .is_some_and(|id| node_ids.contains(&id))
        });
        self.rebuild(doc)
    }

    /// A new map without its fingerprint nodes: the compact AP map a robot carries (fingerprints
    /// are ~200× the size of the APs). Nodes that ways use are kept whatever their tags.
    pub fn without_fingerprints(&self) -> Result<Map, MapError> {
        let referenced = self.referenced_nodes();
        let mut doc = self.doc.clone();
        doc.remove_nodes_where(|e| {
            e.tag("osmAG:node:type")
                .is_some_and(|t| t.trim().eq_ignore_ascii_case("fingerprint"))
                && !e
                    .attr("id")
                    .and_then(|s| s.trim().parse::<i64>().ok())
                    .is_some_and(|id| referenced.contains(&id))
        });
        self.rebuild(doc)
    }

    fn referenced_nodes(&self) -> std::collections::HashSet<i64> {
        self.doc
            .elements_named("way")
            .flat_map(|w| w.child_elements().filter(|c| c.name == "nd"))
            .filter_map(|nd| nd.attr("ref")?.trim().parse::<i64>().ok())
            .collect()
    }

    /// The document as OSM XML (lossless; see [`Document::to_xml`]).
    pub fn to_xml(&self) -> String {
        self.doc.to_xml()
    }

    /// Writes the document to `path` atomically: a temporary file in the same directory is
    /// written, flushed and renamed over the target, so readers never see half a file.
    pub fn write_atomic(&self, path: &Path) -> Result<(), MapError> {
        write_atomic(path, self.to_xml().as_bytes())
    }
}

// The daemon shares one loaded map between threads.
const _: () = {
    const fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Map>();
};

/// Writes bytes to `path` via a temporary sibling file and rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MapError> {
    let io = |action: &'static str| {
        let path = path.to_path_buf();
        move |error| MapError::Io {
            path,
            action,
            error,
        }
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let fname = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "map.osm".into());
    // Unique per process and call, so concurrent writers never share a temporary file.
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let seq = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{fname}.tmp-{}-{seq}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io("creating temporary file"))?;
        f.write_all(bytes).map_err(io("writing temporary file"))?;
        f.sync_all().map_err(io("syncing temporary file"))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io("renaming temporary file over"))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn new_ap_element(id: i64, ap: &NewAccessPoint) -> Element {
    let mut e = Element::new(
        "node",
        vec![
            ("id".into(), id.to_string()),
            ("action".into(), "modify".into()),
            ("visible".into(), "true".into()),
            ("lat".into(), format!("{:.11}", ap.lat)),
            ("lon".into(), format!("{:.11}", ap.lon)),
        ],
    );
    e.push_tag("osmAG:node:type", "AP");
    e.push_tag("osmAG:WiFi:AP:level", &ap.level.to_string());
    if let Some(n) = &ap.name {
        e.push_tag("osmAG:WiFi:AP:name", n);
    }
    let mut counters: Vec<(Option<Band>, usize)> = Vec::new();
    for (mac, band) in &ap.bssids {
        let k = match counters.iter_mut().find(|(b, _)| b == band) {
            Some(c) => {
                c.1 += 1;
                c.1 - 1
            }
            None => {
                counters.push((*band, 1));
                0
            }
        };
        let key = match band {
            Some(b) => format!("osmAG:WiFi:BSSID:{}:{k}", b.label()),
            None => format!("osmAG:WiFi:BSSID:{k}"),
        };
        e.push_tag(&key, &mac.to_string());
    }
    for (k, v) in &ap.extra_tags {
        e.push_tag(k, v);
    }
    e
}
