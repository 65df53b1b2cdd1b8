//! osmAG (OpenStreetMap Area Graph) maps: lossless XML model, metric frame, levels, areas,
//! passages, walls, the wall-crossing index, and AP / fingerprint views.
//!
//! Layers, bottom up: [`doc`] (raw lossless document) ← [`read`] (quick-xml streaming parser)
//! → [`views`] (typed areas / passages / APs / fingerprints) + [`frame`] (WGS84 ENU metres)
//! → [`walls`] (de-duplicated, door-cut wall pieces) → [`Map`] (everything plus Bvh indexes).

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]

pub mod band;
pub mod doc;
pub mod error;
pub mod frame;
pub mod geom;
pub mod mac;
pub mod map;
pub mod read;
pub mod views;
pub mod walls;

pub use band::Band;
pub use doc::{Content, Document, Element};
pub use error::{MapError, MapWarning, WarningKind};
pub use frame::LocalFrame;
pub use mac::{MacAddr, ParseMacError};
pub use map::{Map, MapOptions, NewAccessPoint, write_atomic};
pub use read::parse_document;
pub use views::{AccessPoint, Area, AreaType, Fingerprint, Passage, Reading};
pub use walls::{Wall, WallId};
