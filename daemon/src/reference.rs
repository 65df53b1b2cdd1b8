//! Reference fixes: another implementation's per-point output on the same test set, so `wifiloc
//! eval --reference` can put it in the same table and measure point by point how closely a port
//! follows it.
//!
//! Two formats are read:
//! - the authors' JSON object (`reference_fixes_FingerprintedAreas.json`): keys ending in the
//!   test node id (`fingerprint_point_-539159`), values with `pred: [lon, lat]`, `level`, and
//!   optionally `t` (seconds per point);
//! - our own `eval --fixes` JSON lines (`id`, `lat`, `lon`, `level`, `solve_us`), so two runs of
//!   this tool can be compared. Lines without a fix (`lat`/`lon` null) are kept as no-fix.
//!
//! Self-contained (serde, serde_json, thiserror only) so the fuzz target can include it.

use serde::Deserialize;

/// One point of a reference run.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceFix {
    /// Test node id, as in the test file.
    pub id: i64,
    /// Estimated (lat, lon), degrees; `None` when the reference had no fix there.
    pub lat_lon: Option<(f64, f64)>,
    /// Level the reference reported.
    pub level: Option<i32>,
    /// Time the reference took for this point, s.
    pub seconds: Option<f64>,
}

/// Why a reference file cannot be used; names the entry and what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The text is neither a JSON object of fixes nor JSON lines.
    #[error("{source_name}: {what}")]
    Syntax {
        /// File name for the message.
        source_name: String,
        /// What went wrong, with position.
        what: String,
    },
    /// One entry is malformed.
    #[error("{source_name}: entry {entry}: {what}")]
    Entry {
        /// File name for the message.
        source_name: String,
        /// Key (JSON object) or line number (JSON lines).
        entry: String,
        /// What was expected.
        what: String,
    },
    /// The same test node appears twice.
    #[error("{source_name}: node {id} appears twice (entries {first} and {second})")]
    Duplicate {
        /// File name for the message.
        source_name: String,
        /// The node id.
        id: i64,
        /// First entry.
        first: String,
        /// Second entry.
        second: String,
    },
    /// Nothing to compare against.
    #[error("{source_name}: no reference fixes in the file")]
    Empty {
        /// File name for the message.
        source_name: String,
    },
}

#[derive(Deserialize)]
struct AuthorsEntry {
    pred: Option<Vec<f64>>,
    level: Option<i64>,
    t: Option<f64>,
}

#[derive(Deserialize)]
struct OurLine {
    id: i64,
    lat: Option<f64>,
    lon: Option<f64>,
    level: Option<i64>,
    solve_us: Option<f64>,
}

/// The node id at the end of a key such as `fingerprint_point_-539159` (or a bare id).
fn id_of_key(key: &str) -> Option<i64> {
    let tail = key.rsplit('_').next()?;
    tail.parse().ok()
}

fn check_lat_lon(lat: f64, lon: f64) -> Result<(f64, f64), String> {
    if !(lat.is_finite() && (-90.0..=90.0).contains(&lat)) {
        return Err(format!("latitude {lat} is not in −90…90"));
    }
    if !(lon.is_finite() && (-180.0..=180.0).contains(&lon)) {
        return Err(format!("longitude {lon} is not in −180…180"));
    }
    Ok((lat, lon))
}

fn check_level(level: Option<i64>) -> Result<Option<i32>, String> {
    level
        .map(|l| i32::try_from(l).map_err(|_| format!("level {l} is out of range")))
        .transpose()
}

fn check_seconds(t: Option<f64>) -> Result<Option<f64>, String> {
    match t {
        Some(t) if !(t.is_finite() && t >= 0.0) => {
            Err(format!("time {t} is not a non-negative number"))
        }
        t => Ok(t),
    }
}

/// Parses a reference file (either format; see the module docs), sorted by node id.
pub fn parse_reference(text: &str, source_name: &str) -> Result<Vec<ReferenceFix>, ReferenceError> {
    let entry_err = |entry: String, what: String| ReferenceError::Entry {
        source_name: source_name.to_owned(),
        entry,
        what,
    };
    let mut out: Vec<(String, ReferenceFix)> = Vec::new();
    match serde_json::from_str::<serde_json::Value>(text) {
        Ok(serde_json::Value::Object(map)) if !looks_like_our_line(&map) => {
            for (key, v) in map {
                let id = id_of_key(&key).ok_or_else(|| {
                    entry_err(
                        key.clone(),
                        "expected a key ending in the node id, e.g. fingerprint_point_-539159"
                            .into(),
                    )
                })?;
                let e: AuthorsEntry = serde_json::from_value(v).map_err(|e| {
                    entry_err(
                        key.clone(),
                        format!("expected {{\"pred\": [lon, lat], \"level\": N, \"t\": s}}: {e}"),
                    )
                })?;
                let lat_lon = match e.pred.as_deref() {
                    None => None,
                    Some([lon, lat]) => {
                        Some(check_lat_lon(*lat, *lon).map_err(|w| entry_err(key.clone(), w))?)
                    }
                    Some(p) => {
                        return Err(entry_err(
                            key,
                            format!("pred has {} numbers, expected [lon, lat]", p.len()),
                        ));
                    }
                };
                let level = check_level(e.level).map_err(|w| entry_err(key.clone(), w))?;
                let seconds = check_seconds(e.t).map_err(|w| entry_err(key.clone(), w))?;
                out.push((
                    key,
                    ReferenceFix {
                        id,
                        lat_lon,
                        level,
                        seconds,
                    },
                ));
            }
        }
        Err(e)
            if text
                .lines()
                .map(str::trim)
                .find(|l| !l.is_empty())
                .is_some_and(|l| serde_json::from_str::<serde_json::Value>(l).is_err()) =>
        {
            return Err(ReferenceError::Syntax {
                source_name: source_name.to_owned(),
                what: format!(
                    "expected a JSON object of fixes or JSON lines of `eval --fixes`: {e}"
                ),
            });
        }
        Ok(serde_json::Value::Object(_)) | Err(_) => {
            for (i, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() {
                    continue;
                }
                let entry = format!("line {}", i + 1);
                let l: OurLine = serde_json::from_str(line).map_err(|e| {
                    entry_err(
                        entry.clone(),
                        format!("expected {{\"id\", \"lat\", \"lon\", \"level\"}}: {e}"),
                    )
                })?;
                let lat_lon = match (l.lat, l.lon) {
                    (Some(lat), Some(lon)) => {
                        Some(check_lat_lon(lat, lon).map_err(|w| entry_err(entry.clone(), w))?)
                    }
                    (None, None) => None,
                    _ => {
                        return Err(entry_err(
                            entry,
                            "lat and lon must both be set or both null".into(),
                        ));
                    }
                };
                let level = check_level(l.level).map_err(|w| entry_err(entry.clone(), w))?;
                let seconds = check_seconds(l.solve_us.map(|us| us / 1e6))
                    .map_err(|w| entry_err(entry.clone(), w))?;
                out.push((
                    entry,
                    ReferenceFix {
                        id: l.id,
                        lat_lon,
                        level,
                        seconds,
                    },
                ));
            }
        }
        Ok(other) => {
            return Err(ReferenceError::Syntax {
                source_name: source_name.to_owned(),
                what: format!(
                    "expected a JSON object of fixes or JSON lines, found a JSON {}",
                    kind(&other)
                ),
            });
        }
    }
    if out.is_empty() {
        return Err(ReferenceError::Empty {
            source_name: source_name.to_owned(),
        });
    }
    let mut seen: std::collections::HashMap<i64, &str> = Default::default();
    for (entry, f) in &out {
        if let Some(first) = seen.insert(f.id, entry) {
            return Err(ReferenceError::Duplicate {
                source_name: source_name.to_owned(),
                id: f.id,
                first: first.to_owned(),
                second: entry.clone(),
            });
        }
    }
    let mut fixes: Vec<ReferenceFix> = out.into_iter().map(|(_, f)| f).collect();
    fixes.sort_by_key(|f| f.id);
    Ok(fixes)
}

/// A one-line JSON-lines file is also one JSON object: it is ours if its `id` is a number (the
/// authors' values are all objects).
fn looks_like_our_line(map: &serde_json::Map<String, serde_json::Value>) -> bool {
    map.get("id").is_some_and(serde_json::Value::is_number)
}

fn kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "boolean",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "array",
        serde_json::Value::Object(_) => "object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const AUTHORS: &str = r#"{
 "fingerprint_point_-539159": {"err": 4.46, "level": 2, "pred": [121.5913127436361, 31.179537166784822],
   "true": [121.59129451763, 31.17950012459], "t": 0.58},
 "fingerprint_point_-539165": {"level": 1, "pred": [121.59126, 31.17950]}
}"#;

    #[test]
    fn reads_the_authors_format() {
        let r = parse_reference(AUTHORS, "ref.json").unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[1].id, -539159);
        assert_eq!(r[1].lat_lon, Some((31.179537166784822, 121.5913127436361)));
        assert_eq!(r[1].level, Some(2));
        assert_eq!(r[1].seconds, Some(0.58));
        assert_eq!(r[0].id, -539165);
        assert_eq!(r[0].seconds, None);
    }

    #[test]
    fn reads_our_fixes_lines_including_no_fix() {
        let text = "{\"id\":7,\"lat\":31.1,\"lon\":121.5,\"level\":1,\"err_m\":2.0,\"solve_us\":250.0}\n\
                    \n{\"id\":8,\"lat\":null,\"lon\":null,\"level\":null,\"no_fix\":\"too few APs\"}\n";
        let r = parse_reference(text, "fixes.jsonl").unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].lat_lon, Some((31.1, 121.5)));
        assert_eq!(r[0].seconds, Some(250e-6));
        assert_eq!(r[1].lat_lon, None);
        // A single line is one JSON object too; it must still read as ours.
        let one =
            parse_reference("{\"id\":7,\"lat\":31.1,\"lon\":121.5,\"level\":1}", "x").unwrap();
        assert_eq!(one[0].id, 7);
    }

    #[test]
    fn errors_name_the_entry_and_the_expectation() {
        let bad_pred = r#"{"fingerprint_point_5": {"pred": [121.5], "level": 1}}"#;
        let e = parse_reference(bad_pred, "ref.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ref.json") && e.contains("fingerprint_point_5") && e.contains("[lon, lat]"),
            "{e}"
        );
        let bad_key = r#"{"point_x": {"pred": [121.5, 31.1]}}"#;
        let e = parse_reference(bad_key, "ref.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("point_x") && e.contains("node id"), "{e}");
        let swapped = r#"{"p_1": {"pred": [31.1, 121.5]}}"#;
        let e = parse_reference(swapped, "ref.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("latitude 121.5"), "{e}");
        let e = parse_reference(
            "{\"id\":1,\"lat\":1,\"lon\":2}\n{\"id\":1,\"lat\":1,\"lon\":2}",
            "f",
        )
        .unwrap_err();
        assert!(matches!(e, ReferenceError::Duplicate { id: 1, .. }), "{e}");
        let e = parse_reference("{\"id\":1,\"lat\":1}\n", "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1") && e.contains("both"), "{e}");
        assert!(matches!(
            parse_reference("[1,2]", "f"),
            Err(ReferenceError::Syntax { .. })
        ));
        assert!(matches!(
            parse_reference("", "f"),
            Err(ReferenceError::Empty { .. })
        ));
        assert!(matches!(
            parse_reference("{}", "f"),
            Err(ReferenceError::Empty { .. })
        ));
        let e = parse_reference("hello", "f").unwrap_err().to_string();
        assert!(e.contains("JSON lines"), "{e}");
        // A typo in the authors' multi-line object is reported with its line and column.
        let e = parse_reference("{\n \"p_1\": {\"pred\": [121.5, 31.1],}\n}", "ref.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ref.json") && e.contains("line 2"), "{e}");
    }

    proptest! {
        #[test]
        fn never_panics(text in "\\PC{0,400}") {
            let _ = parse_reference(&text, "fuzz");
        }

        #[test]
        fn written_references_read_back(
            pts in proptest::collection::vec(
                (-1_000_000i64..1_000_000, -89.0f64..89.0, -179.0f64..179.0, -3i32..10, 0.0f64..5.0),
                1..20,
            ),
        ) {
            let mut pts = pts;
            pts.sort_by_key(|p| p.0);
            pts.dedup_by_key(|p| p.0);
            let body: Vec<String> = pts
                .iter()
                .map(|(id, lat, lon, lv, t)| {
                    format!("\"fingerprint_point_{id}\": {{\"pred\": [{lon}, {lat}], \"level\": {lv}, \"t\": {t}}}")
                })
                .collect();
            let text = format!("{{{}}}", body.join(",\n"));
            let r = parse_reference(&text, "gen").unwrap();
            prop_assert_eq!(r.len(), pts.len());
            for (f, (id, lat, lon, lv, t)) in r.iter().zip(&pts) {
                prop_assert_eq!(f.id, *id);
                let (la, lo) = f.lat_lon.unwrap();
                // serde_json's float parser is not always the exact inverse of `Display`.
                prop_assert!((la - lat).abs() < 1e-12 && (lo - lon).abs() < 1e-12);
                prop_assert_eq!(f.level, Some(*lv));
                prop_assert!((f.seconds.unwrap() - t).abs() < 1e-12);
            }
        }
    }
}
