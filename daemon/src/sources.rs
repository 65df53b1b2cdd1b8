//! Turns the configured [`SourceSpec`] into a running scan source, and assembles the
//! standard [`Parts`] (real map engine, real source, iceoryx2) the daemon and the demo run on.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::Sender;
use scanner::{Nl80211Source, ReplaySource, Scan, ScanError, ScanOptions, ScanSource};

use crate::config::{Config, SourceSpec};
use crate::daemon::{FixSink, Parts, SourceFactory};
use crate::engine::Engine;
use crate::locate_engine::{LocateEngine, LocateLoader};
use crate::publish::IceoryxSink;
use crate::report::FixReport;

/// nl80211 that (re)opens the interface on demand: an interface missing at start or
/// unplugged later is a failed scan the daemon retries with backoff, never a crash.
pub struct ReopeningNl80211 {
    interface: String,
    opts: ScanOptions,
    inner: Option<Nl80211Source>,
}

impl ReopeningNl80211 {
    /// Does not touch the kernel yet; the first scan opens the interface.
    pub fn new(interface: &str, opts: ScanOptions) -> ReopeningNl80211 {
        ReopeningNl80211 {
            interface: interface.to_string(),
            opts,
            inner: None,
        }
    }
}

impl ScanSource for ReopeningNl80211 {
    fn scan(&mut self) -> Result<Scan, ScanError> {
        let src = match &mut self.inner {
            Some(s) => s,
            None => {
                let s = Nl80211Source::open(&self.interface, self.opts.clone())?;
                tracing::info!(interface = %self.interface, "nl80211 interface opened");
                self.inner.insert(s)
            }
        };
        let r = src.scan();
        if let Err(
            ScanError::NoSuchInterface(_)
            | ScanError::NotWireless(_)
            | ScanError::Netlink(_)
            | ScanError::Io(_),
        ) = &r
        {
            // The ifindex may change when a dongle comes back: open afresh next time.
            self.inner = None;
        }
        r
    }

    fn set_frequencies(&mut self, mhz: &[u32]) -> bool {
        mhz.clone_into(&mut self.opts.frequencies_mhz);
        if let Some(s) = &mut self.inner {
            s.set_frequencies(mhz);
        }
        true
    }

    fn describe(&self) -> String {
        format!("nl80211 {}", self.interface)
    }
}

/// Opens a replay: osmAG files (`.osm`, fingerprint nodes) or JSON lines. Fingerprints
/// without timestamps are spaced one window plus a second apart, so each is its own window.
pub fn open_replay(path: &Path, speed: f64, window: Duration) -> Result<ReplaySource, String> {
    let is_osm = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("osm") || e.eq_ignore_ascii_case("xml"));
    let src = if is_osm {
        ReplaySource::from_map_file(path, window + Duration::from_secs(1), None)
    } else {
        ReplaySource::from_jsonl(path)
    };
    Ok(src.map_err(|e| e.to_string())?.with_speed(speed))
}

/// The factory for the configured source; `sim` needs the loaded map.
pub fn source_factory(config: &Config) -> SourceFactory {
    let spec = config.source.clone();
    let window = config.window;
    Box::new(
        move |engine: &Arc<dyn Engine>| -> Result<Box<dyn ScanSource>, String> {
            match spec {
                SourceSpec::Nl80211 {
                    interface,
                    channels,
                } => Ok(Box::new(ReopeningNl80211::new(
                    &interface,
                    ScanOptions {
                        frequencies_mhz: channels.initial_frequencies(),
                        ..ScanOptions::default()
                    },
                ))),
                SourceSpec::Replay { path, speed } => {
                    Ok(Box::new(open_replay(&path, speed, window)?))
                }
                SourceSpec::Sim { seed, speed } => {
                    let e = engine
                        .as_any()
                        .downcast_ref::<LocateEngine>()
                        .ok_or("the simulated source needs a map engine")?;
                    Ok(Box::new(crate::sim_source::sim_source(
                        e,
                        seed,
                        speed > 0.0,
                    )?))
                }
            }
        },
    )
}

/// The standard assembly: osmAG + locate engine, the configured source, iceoryx2 publishing.
pub fn standard_parts(
    config: Config,
    observer: Option<Sender<FixReport>>,
    handle_signals: bool,
    notify_systemd: bool,
) -> Parts {
    let service = config.service.clone();
    let sharing = config.shm_group;
    Parts {
        loader: Arc::new(LocateLoader {
            min_aps: config.min_aps,
            method: config.method,
            survey: config.survey.clone(),
        }),
        source: source_factory(&config),
        sink: Box::new(move || {
            Ok(Box::new(IceoryxSink::open_with(&service, sharing)?) as Box<dyn FixSink>)
        }),
        config,
        observer,
        handle_signals,
        notify_systemd,
    }
}
