//! Errors and warnings: every message names the file and the element so a map author can fix it.

use std::path::PathBuf;

/// Why a map could not be loaded or written; each variant says where and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The file could not be read or written at all.
    ///
    /// The OS error is part of the message (not a `source`) so it is printed exactly once
    /// whether callers use `Display` or walk the error chain.
    #[error("{path}: {action}: {error}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// What we were doing ("reading", "writing temporary file", ...).
        action: &'static str,
        /// The operating-system error.
        error: std::io::Error,
    },
    /// The bytes are not well-formed XML (or not UTF-8).
    #[error("{file}:{line}:{column}: malformed XML: {message}")]
    Xml {
        /// Source name (file path or caller-given label).
        file: String,
        /// 1-based line of the problem.
        line: u32,
        /// 1-based column (in characters) of the problem.
        column: u32,
        /// What the XML parser expected.
        message: String,
    },
    /// Well-formed XML that is not an OSM document (wrong root, stray text, bad structure).
    #[error("{file}:{line}: not an OSM document: {message}")]
    NotOsm {
        /// Source name.
        file: String,
        /// 1-based line of the offending element.
        line: u32,
        /// What was expected.
        message: String,
    },
    /// A `<way>` lists an `<nd ref>` that no `<node>` defines.
    #[error("{file}:{line}: way {way_id} references node {node_ref}, which is not in the file")]
    MissingNode {
        /// Source name.
        file: String,
        /// 1-based line of the way.
        line: u32,
        /// The way's id.
        way_id: i64,
        /// The missing node reference, as written.
        node_ref: String,
    },
    /// A node's coordinate is missing, not a number, or outside WGS84 range.
    #[error("{file}:{line}: node {node_id}: {message}")]
    BadCoordinate {
        /// Source name.
        file: String,
        /// 1-based line of the node.
        line: u32,
        /// The node's id attribute as written.
        node_id: String,
        /// What is wrong and what was expected.
        message: String,
    },
    /// An element id (node/way/relation) or nd ref is missing or not an integer, or duplicated.
    #[error("{file}:{line}: {message}")]
    BadId {
        /// Source name.
        file: String,
        /// 1-based line of the element.
        line: u32,
        /// What is wrong.
        message: String,
    },
    /// The document has no nodes and no ways.
    #[error("{file}: empty map: no nodes or ways")]
    Empty {
        /// Source name.
        file: String,
    },
    /// The document has no usable `osmAG:type=area` way, so there is no building.
    #[error(
        "{file}: map has no areas (ways tagged osmAG:type=area with a level and at least 3 nodes)"
    )]
    NoAreas {
        /// Source name.
        file: String,
    },
    /// An edit was refused because it would break the document.
    #[error("{file}: edit refused: {message}")]
    Edit {
        /// Source name.
        file: String,
        /// Why.
        message: String,
    },
}

/// Problems that do not stop loading but that a map author should know about.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MapWarning {
    /// OSM id of the element concerned (way or node).
    pub element_id: i64,
    /// 1-based source line of that element.
    pub line: u32,
    /// Machine-readable category, for counting and filtering.
    pub kind: WarningKind,
    /// Human-readable explanation, including how it was handled.
    pub message: String,
}

impl std::fmt::Display for MapWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

/// Categories of [`MapWarning`], so tools can summarise them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WarningKind {
    /// Area or passage lacks a usable `level` tag; it is left out of the typed views.
    MissingLevel,
    /// Area way is not closed (first node != last node); it is closed implicitly.
    NotClosed,
    /// Area polygon has fewer than 3 distinct vertices or zero area: its edges stay walls,
    /// but it takes no part in point queries or area sums.
    DegeneratePolygon,
    /// Area polygon edges cross each other: kept, containment uses the even-odd rule.
    SelfIntersecting,
    /// Passage does not have exactly two nodes; its first and last node are used.
    PassageShape,
    /// Two passages on one level use the same two nodes (one door, two room pairs).
    DuplicatePassage,
    /// Passage does not lie on any wall, so no door was cut.
    PassageNotOnWall,
    /// A tag value could not be parsed (MAC, RSSI, number); the value is ignored.
    BadTagValue,
    /// An AP lists the same BSSID more than once; the duplicate is ignored.
    DuplicateBssid,
    /// A fingerprint reading index has a BSSID but no RSSI (or the reverse); it is ignored.
    IncompleteReading,
    /// An AP or fingerprint node has no level/floor tag; it is left out of the typed views.
    MissingNodeLevel,
    /// Two nodes share an id; references use the first, both appear in node views.
    DuplicateId,
    /// `osmAG:parent` names no area on the same level.
    UnknownParent,
}
