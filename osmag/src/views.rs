//! Typed views over the raw document: areas, passages, access points and fingerprints.
//!
//! Elements with `action='delete'` or `visible='false'` are deleted objects in JOSM's format:
//! they stay in the document (lossless) but take no part in any view.

use crate::band::Band;
use crate::doc::{Document, Element};
use crate::error::{MapError, MapWarning, WarningKind};
use crate::frame::LocalFrame;
use crate::geom;
use crate::mac::MacAddr;
use serde::Serialize;
use std::collections::HashMap;

/// What kind of space an area is (`osmAG:areaType`), because stairs and structures behave
/// differently from rooms for localisation and plotting.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AreaType {
    /// An ordinary room or corridor.
    Room,
    /// A stairwell (connects levels).
    Stairs,
    /// An elevator shaft (connects levels).
    Elevator,
    /// A building or floor outline that contains rooms.
    Structure,
    /// Any other value, kept verbatim.
    Other(String),
    /// No `osmAG:areaType` tag.
    Unspecified,
}

impl AreaType {
    /// Parses the tag value (case-insensitive for the known kinds).
    pub fn from_tag(v: Option<&str>) -> AreaType {
        match v.map(|s| s.trim().to_ascii_lowercase()) {
            None => AreaType::Unspecified,
            Some(s) => match s.as_str() {
                "room" => AreaType::Room,
                "stairs" => AreaType::Stairs,
                "elevator" => AreaType::Elevator,
                "structure" => AreaType::Structure,
                _ => AreaType::Other(v.unwrap_or_default().to_string()),
            },
        }
    }

    /// The tag spelling, for printing and JSON.
    pub fn as_str(&self) -> &str {
        match self {
            AreaType::Room => "room",
            AreaType::Stairs => "stairs",
            AreaType::Elevator => "elevator",
            AreaType::Structure => "structure",
            AreaType::Other(s) => s,
            AreaType::Unspecified => "",
        }
    }
}

/// A room, corridor, stairwell or outline: the building's spaces, in metres.
#[derive(Debug, Clone, Serialize)]
pub struct Area {
    /// OSM id of the way.
    pub way_id: i64,
    /// `name` tag.
    pub name: Option<String>,
    /// `osmAG:areaType`.
    pub area_type: AreaType,
    /// `level` tag (floor number).
    pub level: i32,
    /// `osmAG:parent` (name of the containing area).
    pub parent: Option<String>,
    /// Index into [`crate::Map::areas`] of the parent, when it names an area on the same level.
    pub parent_index: Option<usize>,
    /// Open ring (no repeated closing vertex) in local metres, as drawn.
    pub polygon: Vec<[f64; 2]>,
    /// Node ids of the ring, parallel to `polygon`.
    pub node_ids: Vec<i64>,
    /// `height` tag in metres.
    pub height: Option<f64>,
    /// Absolute polygon area in m² (0 for degenerate polygons).
    pub area_m2: f64,
    /// False for degenerate polygons: they contribute walls but not point queries.
    pub valid: bool,
    /// Polygon edges cross each other (containment then uses the even-odd rule).
    pub self_intersecting: bool,
    /// 1-based source line of the way.
    pub line: u32,
}

impl Area {
    /// Whether `p` is inside this area (even-odd rule; false for degenerate polygons).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        self.valid && geom::point_in_ring(&self.polygon, p)
    }

    /// Mean of the ring vertices, a cheap label position.
    pub fn centroid(&self) -> [f64; 2] {
        let n = self.polygon.len().max(1) as f64;
        let s = self
            .polygon
            .iter()
            .fold([0.0, 0.0], |acc, p| [acc[0] + p[0], acc[1] + p[1]]);
        [s[0] / n, s[1] / n]
    }
}

/// A door: a two-node way on the boundary between two areas.
#[derive(Debug, Clone, Serialize)]
pub struct Passage {
    /// OSM id of the way.
    pub way_id: i64,
    /// `level` tag.
    pub level: i32,
    /// `name` tag.
    pub name: Option<String>,
    /// `osmAG:from` area name.
    pub from: Option<String>,
    /// `osmAG:to` area name.
    pub to: Option<String>,
    /// First endpoint, local metres.
    pub a: [f64; 2],
    /// Second endpoint, local metres.
    pub b: [f64; 2],
    /// Node ids of the two endpoints.
    pub node_ids: [i64; 2],
    /// 1-based source line.
    pub line: u32,
}

/// A WiFi access point node with its BSSIDs, which the signal model places in 3D.
#[derive(Debug, Clone, Serialize)]
pub struct AccessPoint {
    /// OSM node id.
    pub node_id: i64,
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// Local metres.
    pub xy: [f64; 2],
    /// `osmAG:WiFi:AP:level` (or `level`).
    pub level: i32,
    /// Every BSSID with its band when the tag names one; first occurrence order, no duplicates.
    pub bssids: Vec<(MacAddr, Option<Band>)>,
    /// `osmAG:WiFi:AP:name`.
    pub name: Option<String>,
    /// `osmAG:WiFi:AP:learn`: a surveyed true position used for calibration.
    pub learn: bool,
    /// All tags of the node, in order (so tools can carry unknown ones along). Channel tags
    /// (`osmAG:WIFI:Frequency:<MHz>` = `<MHz>`, or the paper's band form `…:5G` = `5G`) are
    /// read by the daemon's `channels = "map"` (`daemon/src/channels.rs`), not here.
    pub tags: Vec<(String, String)>,
}

/// One RSSI reading of a fingerprint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reading {
    /// Which BSSID.
    pub bssid: MacAddr,
    /// Received strength in dBm, as stored (artefacts such as positive values are kept).
    pub rssi_dbm: f64,
    /// Channel centre frequency when tagged.
    pub freq_mhz: Option<u32>,
}

/// A WiFi scan recorded at a known robot pose (survey or test point).
#[derive(Debug, Clone, Serialize)]
pub struct Fingerprint {
    /// OSM node id.
    pub node_id: i64,
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// Local metres.
    pub xy: [f64; 2],
    /// `osmAG:WiFi:Fingerprint:Floor` (or `level`).
    pub level: i32,
    /// Readings in index order of their `:k` suffix.
    pub readings: Vec<Reading>,
    /// `osmAG:WiFi:Yaw`, radians.
    pub yaw: Option<f64>,
    /// `time_start_ns`.
    pub time_start_ns: Option<i64>,
    /// `osmAG:WiFi:Learn`: used for parameter learning.
    pub learn: bool,
}

/// A validated node position, shared by the views.
#[derive(Debug, Clone, Copy)]
pub(crate) struct NodePos {
    pub lat: f64,
    pub lon: f64,
}

/// Whether JOSM considers the element deleted.
pub(crate) fn is_deleted(e: &Element) -> bool {
    e.attr("action").is_some_and(|a| a.trim() == "delete")
        || e.attr("visible").is_some_and(|v| v.trim() == "false")
}

fn parse_id(e: &Element, file: &str) -> Result<i64, MapError> {
    let raw = e.attr("id").ok_or_else(|| MapError::BadId {
        file: file.to_string(),
        line: e.line(),
        message: format!("<{}> has no id attribute", e.name),
    })?;
    raw.trim().parse::<i64>().map_err(|_| MapError::BadId {
        file: file.to_string(),
        line: e.line(),
        message: format!("<{}> id {raw:?} is not an integer", e.name),
    })
}

/// Truthy tag values as the datasets spell them ("True", "true", "1", "yes").
pub(crate) fn truthy(v: Option<&str>) -> bool {
    v.is_some_and(|s| matches!(s.trim().to_ascii_lowercase().as_str(), "true" | "1" | "yes"))
}

fn parse_level(v: Option<&str>) -> Option<i32> {
    let s = v?.trim();
    if let Ok(l) = s.parse::<i32>() {
        return Some(l);
    }
    // "2.0" is sometimes written by scripts.
    let f = s.parse::<f64>().ok()?;
    (f.fract() == 0.0 && f.abs() < 1e6).then_some(f as i32)
}

/// Validates all nodes (ids, coordinates) and returns their positions by id.
pub(crate) fn collect_nodes(
    doc: &Document,
    file: &str,
    warnings: &mut Vec<MapWarning>,
) -> Result<HashMap<i64, NodePos>, MapError> {
    let mut out = HashMap::with_capacity(doc.node_count());
    for e in doc.elements_named("node") {
        let id = parse_id(e, file)?;
        let coord = |names: [&str; 2], what: &str, limit: f64| -> Result<f64, MapError> {
            let raw = e.attr(names[0]).or_else(|| e.attr(names[1]));
            let bad = |message: String| MapError::BadCoordinate {
                file: file.to_string(),
                line: e.line(),
                node_id: e.attr("id").unwrap_or("?").to_string(),
                message,
            };
            let raw = raw.ok_or_else(|| {
                bad(format!(
                    "missing {what} (expected a `{}` or `{}` attribute)",
                    names[0], names[1]
                ))
            })?;
            let v: f64 = raw
                .trim()
                .parse()
                .map_err(|_| bad(format!("{what} {raw:?} is not a number")))?;
            if !v.is_finite() || v.abs() > limit {
                return Err(bad(format!(
                    "{what} {raw} is out of range (expected -{limit}..{limit} degrees)"
                )));
            }
            Ok(v)
        };
        let lat = coord(["lat", "latitude"], "latitude", 90.0)?;
        let lon = coord(["lon", "longitude"], "longitude", 180.0)?;
        match out.entry(id) {
            std::collections::hash_map::Entry::Occupied(_) => {
                // Real files have this (wifi_data.osm reuses 5 map node ids for fingerprints).
                // Way references keep meaning the first definition; the later node still
                // appears in the AP / fingerprint views with its own coordinates.
                warnings.push(MapWarning {
                    element_id: id,
                    line: e.line(),
                    kind: WarningKind::DuplicateId,
                    message: format!(
                        "node id {id} is defined again; way references use the first definition"
                    ),
                });
            }
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(NodePos { lat, lon });
            }
        }
    }
    Ok(out)
}

/// A way resolved to its node ids, with tags looked up lazily.
pub(crate) struct RawWay<'a> {
    pub id: i64,
    pub elem: &'a Element,
    pub nodes: Vec<i64>,
}

/// Validates every way's id and node references (missing node → error naming both).
pub(crate) fn collect_ways<'a>(
    doc: &'a Document,
    nodes: &HashMap<i64, NodePos>,
    file: &str,
) -> Result<Vec<RawWay<'a>>, MapError> {
    let mut out = Vec::with_capacity(doc.way_count());
    let mut seen = std::collections::HashSet::new();
    for e in doc.elements_named("way") {
        let id = parse_id(e, file)?;
        if !seen.insert(id) {
            return Err(MapError::BadId {
                file: file.to_string(),
                line: e.line(),
                message: format!("way id {id} is defined twice"),
            });
        }
        let mut refs = Vec::new();
        for nd in e.child_elements().filter(|c| c.name == "nd") {
            let raw = nd.attr("ref").unwrap_or("");
            let r = raw
                .trim()
                .parse::<i64>()
                .ok()
                .filter(|r| nodes.contains_key(r));
            match r {
                Some(r) => refs.push(r),
                None => {
                    return Err(MapError::MissingNode {
                        file: file.to_string(),
                        line: nd.line(),
                        way_id: id,
                        node_ref: raw.to_string(),
                    });
                }
            }
        }
        out.push(RawWay {
            id,
            elem: e,
            nodes: refs,
        });
    }
    Ok(out)
}

/// Whether a way is an area: `osmAG:type=area`, or (Figure 2 form) untyped with an areaType.
pub(crate) fn is_area_way(e: &Element) -> bool {
    match e.tag("osmAG:type") {
        Some(t) => t.trim().eq_ignore_ascii_case("area"),
        None => e.tag("osmAG:areaType").is_some(),
    }
}

/// Whether a way is a passage (`osmAG:type=passage`).
pub(crate) fn is_passage_way(e: &Element) -> bool {
    e.tag("osmAG:type")
        .is_some_and(|t| t.trim().eq_ignore_ascii_case("passage"))
}

fn warn(w: &mut Vec<MapWarning>, id: i64, line: u32, kind: WarningKind, message: String) {
    w.push(MapWarning {
        element_id: id,
        line,
        kind,
        message,
    });
}

/// Builds the area view; `frame` converts node positions to metres.
pub(crate) fn build_areas(
    ways: &[RawWay<'_>],
    nodes: &HashMap<i64, NodePos>,
    frame: &LocalFrame,
    warnings: &mut Vec<MapWarning>,
) -> Vec<Area> {
    let mut areas = Vec::new();
    for w in ways
        .iter()
        .filter(|w| !is_deleted(w.elem) && is_area_way(w.elem))
    {
        let line = w.elem.line();
        let Some(level) = parse_level(w.elem.tag("level")) else {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::MissingLevel,
                format!(
                    "area way {} has no integer `level` tag ({:?}); left out of areas and walls",
                    w.id,
                    w.elem.tag("level")
                ),
            );
            continue;
        };
        let mut ids = w.nodes.clone();
        if ids.len() >= 2 && ids.first() == ids.last() {
            ids.pop();
        } else if ids.len() >= 2 {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::NotClosed,
                format!("area way {} is not closed; closed implicitly", w.id),
            );
        }
        // Consecutive repeated nodes add nothing; drop them (the ring is unchanged).
        ids.dedup();
        while ids.len() > 1 && ids.first() == ids.last() {
            ids.pop();
        }
        let polygon: Vec<[f64; 2]> = ids
            .iter()
            .filter_map(|id| nodes.get(id))
            .map(|n| frame.to_local(n.lat, n.lon))
            .collect();
        let a = geom::signed_area(&polygon).abs();
        let distinct = {
            let mut v: Vec<(u64, u64)> = polygon
                .iter()
                .map(|p| (p[0].to_bits(), p[1].to_bits()))
                .collect();
            v.sort_unstable();
            v.dedup();
            v.len()
        };
        let valid = distinct >= 3 && !nearly_collinear(&polygon);
        if !valid {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::DegeneratePolygon,
                format!(
                    "area way {} is degenerate ({distinct} distinct vertices, {a:.3} m²); its edges are walls but it is not used for point queries",
                    w.id
                ),
            );
        }
        let self_intersecting = valid && ring_self_intersects(&polygon);
        if self_intersecting {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::SelfIntersecting,
                format!(
                    "area way {} is self-intersecting; kept, containment uses the even-odd rule",
                    w.id
                ),
            );
        }
        let height = w.elem.tag("height").and_then(|h| {
            let v = h.trim().trim_end_matches('m').trim().parse::<f64>().ok();
            if v.is_none() {
                warn(
                    warnings,
                    w.id,
                    line,
                    WarningKind::BadTagValue,
                    format!("area way {}: height {h:?} is not a number; ignored", w.id),
                );
            }
            v
        });
        areas.push(Area {
            way_id: w.id,
            name: w.elem.tag("name").map(str::to_string),
            area_type: AreaType::from_tag(w.elem.tag("osmAG:areaType")),
            level,
            parent: w.elem.tag("osmAG:parent").map(str::to_string),
            parent_index: None,
            polygon,
            node_ids: ids,
            height,
            area_m2: if valid { a } else { 0.0 },
            valid,
            self_intersecting,
            line,
        });
    }
    // Resolve parents by name on the same level.
    let mut by_name: HashMap<(i32, &str), usize> = HashMap::new();
    for (i, a) in areas.iter().enumerate() {
        if let Some(n) = &a.name {
            by_name.entry((a.level, n.as_str())).or_insert(i);
        }
    }
    let resolved: Vec<Option<usize>> = areas
        .iter()
        .map(|a| {
            a.parent
                .as_deref()
                .and_then(|p| by_name.get(&(a.level, p)).copied())
        })
        .collect();
    // One warning per (parent name, level), attributed to the first area using it.
    let mut unknown: Vec<(String, i32, usize, i64, u32)> = Vec::new();
    for (a, r) in areas.iter().zip(&resolved) {
        if let (Some(p), None) = (&a.parent, r) {
            match unknown.iter_mut().find(|u| &u.0 == p && u.1 == a.level) {
                Some(u) => u.2 += 1,
                None => unknown.push((p.clone(), a.level, 1, a.way_id, a.line)),
            }
        }
    }
    for (name, level, count, way_id, line) in unknown {
        warn(
            warnings,
            way_id,
            line,
            WarningKind::UnknownParent,
            format!(
                "osmAG:parent {name:?} (area way {way_id} and {} more on level {level}) names no area on that level; parent left unresolved",
                count - 1
            ),
        );
    }
    for (a, r) in areas.iter_mut().zip(resolved) {
        a.parent_index = r;
    }
    areas
}

/// Whether every vertex lies within [`crate::walls::SNAP_M`] of the line through two far-apart
/// vertices (a polygon folded onto a line), a geometric test that does not depend on the
/// signed area (a symmetric bow tie has zero signed area but is not degenerate).
fn nearly_collinear(ring: &[[f64; 2]]) -> bool {
    let Some(&p0) = ring.first() else {
        return true;
    };
    let far = |from: [f64; 2]| {
        ring.iter()
            .copied()
            .max_by(|a, b| geom::dist(from, *a).total_cmp(&geom::dist(from, *b)))
            .unwrap_or(from)
    };
    let p = far(p0);
    let q = far(p);
    if geom::dist(p, q) < crate::walls::SNAP_M {
        return true;
    }
    ring.iter()
        .all(|&r| geom::project(p, q, r).1 < crate::walls::SNAP_M)
}

/// Whether any two non-adjacent edges of the ring touch; a Bvh over edge boxes keeps this
/// near-linear for real polygons and bounded for hostile ones.
fn ring_self_intersects(ring: &[[f64; 2]]) -> bool {
    use parry2d_f64::bounding_volume::Aabb;
    use parry2d_f64::math::Vector;
    use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};
    let n = ring.len();
    if n < 4 {
        return false;
    }
    let edge = |i: usize| (ring[i], ring[(i + 1) % n]);
    let boxes: Vec<Aabb> = (0..n)
        .map(|i| {
            let (a, b) = edge(i);
            Aabb::new(
                Vector::new(a[0].min(b[0]), a[1].min(b[1])),
                Vector::new(a[0].max(b[0]), a[1].max(b[1])),
            )
        })
        .collect();
    let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes);
    for (i, bx) in boxes.iter().enumerate() {
        let (a, b) = edge(i);
        for j in bvh.intersect_aabb(bx) {
            let j = j as usize;
            // Each pair once; skip the edge itself and its two neighbours (they share a vertex).
            if j <= i || j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (c, d) = edge(j);
            if geom::segments_touch(a, b, c, d) {
                return true;
            }
        }
    }
    false
}

/// Builds the passage view.
pub(crate) fn build_passages(
    ways: &[RawWay<'_>],
    nodes: &HashMap<i64, NodePos>,
    frame: &LocalFrame,
    warnings: &mut Vec<MapWarning>,
) -> Vec<Passage> {
    let mut out = Vec::new();
    for w in ways
        .iter()
        .filter(|w| !is_deleted(w.elem) && is_passage_way(w.elem))
    {
        let line = w.elem.line();
        let Some(level) = parse_level(w.elem.tag("level")) else {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::MissingLevel,
                format!(
                    "passage way {} has no integer `level` tag; no door is cut",
                    w.id
                ),
            );
            continue;
        };
        let (Some(&first), Some(&last)) = (w.nodes.first(), w.nodes.last()) else {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::PassageShape,
                format!("passage way {} has no nodes; ignored", w.id),
            );
            continue;
        };
        if w.nodes.len() != 2 {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::PassageShape,
                format!(
                    "passage way {} has {} nodes (expected 2); its first and last node are used",
                    w.id,
                    w.nodes.len()
                ),
            );
        }
        let p = |id: i64| {
            nodes
                .get(&id)
                .map(|n| frame.to_local(n.lat, n.lon))
                .unwrap_or([f64::NAN, f64::NAN])
        };
        if let Some(other) = out.iter().find(|o: &&Passage| {
            o.level == level && (o.node_ids == [first, last] || o.node_ids == [last, first])
        }) {
            warn(
                warnings,
                w.id,
                line,
                WarningKind::DuplicatePassage,
                format!(
                    "passage way {} ({} → {}) uses the same two nodes as passage way {} ({} → {}); both kept",
                    w.id,
                    w.elem.tag("osmAG:from").unwrap_or("?"),
                    w.elem.tag("osmAG:to").unwrap_or("?"),
                    other.way_id,
                    other.from.as_deref().unwrap_or("?"),
                    other.to.as_deref().unwrap_or("?"),
                ),
            );
        }
        out.push(Passage {
            way_id: w.id,
            level,
            name: w.elem.tag("name").map(str::to_string),
            from: w.elem.tag("osmAG:from").map(str::to_string),
            to: w.elem.tag("osmAG:to").map(str::to_string),
            a: p(first),
            b: p(last),
            node_ids: [first, last],
            line,
        });
    }
    out
}

fn node_type(e: &Element) -> Option<String> {
    e.tag("osmAG:node:type")
        .map(|t| t.trim().to_ascii_lowercase())
}

/// Key of a BSSID tag split into (band label, index): `osmAG:WiFi:BSSID[:band][:k]`.
fn bssid_key(k: &str) -> Option<(Option<&str>, Option<&str>)> {
    let rest = strip_prefix_ci(k, "osmAG:WiFi:BSSID")?;
    if rest.is_empty() {
        return Some((None, None));
    }
    let rest = rest.strip_prefix(':')?;
    let parts: Vec<&str> = rest.split(':').collect();
    match parts.as_slice() {
        [one] if one.chars().all(|c| c.is_ascii_digit()) => Some((None, Some(one))),
        [one] => Some((Some(one), None)),
        [band, idx] => Some((Some(band), Some(idx))),
        _ => None,
    }
}

/// Builds the AP and fingerprint views from node tags.
pub(crate) fn build_wifi_nodes(
    doc: &Document,
    frame: &LocalFrame,
    warnings: &mut Vec<MapWarning>,
) -> (Vec<AccessPoint>, Vec<Fingerprint>) {
    let mut aps = Vec::new();
    let mut fps = Vec::new();
    for e in doc.elements_named("node") {
        if is_deleted(e) {
            continue;
        }
        let Some(t) = node_type(e) else { continue };
        let Some(id) = e.attr("id").and_then(|s| s.trim().parse::<i64>().ok()) else {
            continue; // unreachable: collect_nodes validated ids
        };
        // The element's own coordinates (validated by collect_nodes), not the id table's:
        // a duplicate id must not move this node onto another one.
        let Some(pos) = own_position(e) else {
            continue;
        };
        let line = e.line();
        match t.as_str() {
            "ap" => {
                if let Some(ap) = build_ap(e, id, pos, frame, warnings) {
                    aps.push(ap);
                }
            }
            "fingerprint" => {
                if let Some(fp) = build_fingerprint(e, id, pos, frame, warnings) {
                    fps.push(fp);
                }
            }
            _ => {
                let _ = line;
            }
        }
    }
    (aps, fps)
}

fn build_ap(
    e: &Element,
    id: i64,
    pos: NodePos,
    frame: &LocalFrame,
    warnings: &mut Vec<MapWarning>,
) -> Option<AccessPoint> {
    let line = e.line();
    let level_tag = e.tag("osmAG:WiFi:AP:level").or_else(|| e.tag("level"));
    let Some(level) = parse_level(level_tag) else {
        warn(
            warnings,
            id,
            line,
            WarningKind::MissingNodeLevel,
            format!(
                "AP node {id} has no integer osmAG:WiFi:AP:level (or level) tag ({level_tag:?}); left out of access points"
            ),
        );
        return None;
    };
    let mut bssids: Vec<(MacAddr, Option<Band>)> = Vec::new();
    for (k, v) in e.tags() {
        let Some((band_label, _idx)) = bssid_key(k) else {
            continue;
        };
        let band = match band_label {
            None => None,
            Some(l) => {
                let b = Band::from_label(l);
                if b.is_none() {
                    warn(
                        warnings,
                        id,
                        line,
                        WarningKind::BadTagValue,
                        format!(
                            "AP node {id}: tag {k}: unknown band {l:?}; BSSID kept without band"
                        ),
                    );
                }
                b
            }
        };
        match v.parse::<MacAddr>() {
            Ok(mac) => {
                if bssids.iter().any(|(m, _)| *m == mac) {
                    warn(
                        warnings,
                        id,
                        line,
                        WarningKind::DuplicateBssid,
                        format!("AP node {id}: BSSID {mac} listed again in {k}; duplicate ignored"),
                    );
                } else {
                    bssids.push((mac, band));
                }
            }
            Err(err) => warn(
                warnings,
                id,
                line,
                WarningKind::BadTagValue,
                format!("AP node {id}: tag {k}: {err}; ignored"),
            ),
        }
    }
    Some(AccessPoint {
        node_id: id,
        lat: pos.lat,
        lon: pos.lon,
        xy: frame.to_local(pos.lat, pos.lon),
        level,
        bssids,
        name: e.tag("osmAG:WiFi:AP:name").map(str::to_string),
        learn: truthy(e.tag("osmAG:WiFi:AP:learn")),
        tags: e
            .tags()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
    })
}

/// One reading index `k` being assembled: (BSSID:k, RSSI:k, Freq:k).
type Slot = (Option<MacAddr>, Option<f64>, Option<u32>);

fn build_fingerprint(
    e: &Element,
    id: i64,
    pos: NodePos,
    frame: &LocalFrame,
    warnings: &mut Vec<MapWarning>,
) -> Option<Fingerprint> {
    let line = e.line();
    let floor_tag = e
        .tag("osmAG:WiFi:Fingerprint:Floor")
        .or_else(|| e.tag("level"));
    let Some(level) = parse_level(floor_tag) else {
        warn(
            warnings,
            id,
            line,
            WarningKind::MissingNodeLevel,
            format!(
                "fingerprint node {id} has no integer osmAG:WiFi:Fingerprint:Floor (or level) tag ({floor_tag:?}); left out of fingerprints"
            ),
        );
        return None;
    };
    // index -> (bssid, rssi, freq)
    let mut slots: std::collections::BTreeMap<u64, Slot> = std::collections::BTreeMap::new();
    let bad = |k: &str, v: &str, what: &str, warnings: &mut Vec<MapWarning>| {
        warn(
            warnings,
            id,
            line,
            WarningKind::BadTagValue,
            format!("fingerprint node {id}: tag {k}={v:?} is not {what}; ignored"),
        )
    };
    for (k, v) in e.tags() {
        let Some(rest) = strip_prefix_ci(k, "osmAG:WiFi:") else {
            continue;
        };
        let Some((field, idx)) = rest.rsplit_once(':') else {
            continue;
        };
        let Ok(idx) = idx.parse::<u64>() else {
            continue;
        };
        let slot = slots.entry(idx).or_default();
        if field.eq_ignore_ascii_case("BSSID") {
            match v.parse::<MacAddr>() {
                Ok(m) => slot.0 = Some(m),
                Err(_) => bad(k, v, "a MAC address", warnings),
            }
        } else if field.eq_ignore_ascii_case("RSSI") {
            match v.trim().parse::<f64>() {
                Ok(r) if r.is_finite() => slot.1 = Some(r),
                _ => bad(k, v, "a number (dBm)", warnings),
            }
        } else if field.eq_ignore_ascii_case("Freq") {
            match v.trim().parse::<f64>() {
                Ok(f) if f.is_finite() && f > 0.0 && f < 1e6 => slot.2 = Some(f.round() as u32),
                _ => bad(k, v, "a frequency in MHz", warnings),
            }
        }
    }
    let mut readings = Vec::with_capacity(slots.len());
    for (idx, (b, r, f)) in slots {
        match (b, r) {
            (Some(bssid), Some(rssi_dbm)) => readings.push(Reading {
                bssid,
                rssi_dbm,
                freq_mhz: f,
            }),
            (None, None) => {}
            _ => warn(
                warnings,
                id,
                line,
                WarningKind::IncompleteReading,
                format!("fingerprint node {id}: reading {idx} lacks a BSSID or an RSSI; ignored"),
            ),
        }
    }
    let yaw = e.tag("osmAG:WiFi:Yaw").and_then(|y| {
        let v = y.trim().parse::<f64>().ok().filter(|v| v.is_finite());
        if v.is_none() {
            bad("osmAG:WiFi:Yaw", y, "a number (radians)", warnings);
        }
        v
    });
    let time_start_ns = e
        .tag("time_start_ns")
        .and_then(|t| t.trim().parse::<i64>().ok());
    Some(Fingerprint {
        node_id: id,
        lat: pos.lat,
        lon: pos.lon,
        xy: frame.to_local(pos.lat, pos.lon),
        level,
        readings,
        yaw,
        time_start_ns,
        learn: truthy(e.tag("osmAG:WiFi:Learn")),
    })
}

fn own_position(e: &Element) -> Option<NodePos> {
    let g = |a: &str, b: &str| e.attr(a).or_else(|| e.attr(b))?.trim().parse::<f64>().ok();
    Some(NodePos {
        lat: g("lat", "latitude")?,
        lon: g("lon", "longitude")?,
    })
}

fn strip_prefix_ci<'a>(s: &'a str, p: &str) -> Option<&'a str> {
    if s.len() >= p.len() && s.is_char_boundary(p.len()) && s[..p.len()].eq_ignore_ascii_case(p) {
        Some(&s[p.len()..])
    } else {
        None
    }
}
