//! The daemon loop: owns the threads, the clocks, iceoryx2, the socket and the signals, and
//! feeds the pure [`Core`] with what happens.
//!
//! Threads: *scan* (owns the [`ScanSource`], scans back to back, pushes into a small bounded
//! channel that drops the oldest scan when full, so a slow solve or subscriber never stalls
//! scanning), *main* (this loop: solve, publish, reload, watchdog), *control* (the status
//! socket), *signals* (SIGHUP → reload, SIGTERM/SIGINT → stop).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{
    Receiver, RecvTimeoutError, Sender, TrySendError, bounded, select, unbounded,
};
use scanner::{ScanError, ScanSource};
use shm_protocol::Stamps;
use shm_protocol::pose::{FixReason, FixStatus, PoseFix};

use crate::channels::{MapChannels, ScanPlanner};
use crate::config::{Config, SourceSpec};
use crate::control::{ControlSocket, Handler};
use crate::engine::{Engine, EngineLoader, SolveOptions};
use crate::report::{ApInfo, DaemonState, ErrorInfo, FixReport, MapIdentity, MapInfo, StatusInfo};
use crate::window::{Core, Published};

/// Scans buffered between the scan thread and the solver; older ones are overwritten.
const SCAN_QUEUE: usize = 4;
/// Fix lines buffered per `watch` client before its oldest are dropped.
const WATCH_QUEUE: usize = 16;
/// How long a shutdown waits for a scan in progress before leaving it behind.
const SCAN_JOIN_TIMEOUT: Duration = Duration::from_millis(500);

/// Where published fixes go: iceoryx2 in the daemon, a vector in tests.
pub trait FixSink {
    /// Publishes one message.
    fn publish(&mut self, msg: &PoseFix) -> Result<(), String>;
    /// Called a few times per second between fixes (hands history to new subscribers).
    fn maintain(&mut self) {}
}

/// Messages to the main loop from signals, the socket and embedders (demo, tests).
#[derive(Debug)]
pub enum Ctl {
    /// Re-read the map; the reply (if asked for) says what happened.
    Reload(Option<Sender<Result<MapInfo, String>>>),
    /// Shut down cleanly.
    Stop,
}

/// What the scan thread reports.
#[derive(Debug)]
enum ScanEvent {
    Scan(scanner::Scan),
    Failed {
        reason: FixReason,
        message: String,
        retry_in: Duration,
    },
    Ended,
}

/// Why the daemon could not start (it never exits with an error once running).
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The map could not be loaded.
    #[error("cannot load map: {0}")]
    Map(String),
    /// The scan source could not be opened.
    #[error("cannot open scan source {source_desc}: {msg}")]
    Source {
        /// The configured source.
        source_desc: String,
        /// Why.
        msg: String,
    },
    /// iceoryx2 publishing could not be set up.
    #[error("cannot publish over iceoryx2: {0}")]
    Publish(String),
    /// The status socket could not be bound.
    #[error(transparent)]
    Control(#[from] crate::control::ControlError),
    /// A thread or signal handler could not be started.
    #[error("cannot start: {0}")]
    Start(String),
}

/// Exponential backoff for failing scans: 0.5 s doubling to a cap, reset by a good scan.
#[derive(Debug, Clone)]
pub struct Backoff {
    next: Duration,
    initial: Duration,
    cap: Duration,
}

impl Backoff {
    /// 0.5 s first, at most `cap`.
    pub fn new(cap: Duration) -> Backoff {
        let initial = Duration::from_millis(500).min(cap);
        Backoff {
            next: initial,
            initial,
            cap,
        }
    }

    /// The delay before the next retry (and doubles the one after).
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.cap);
        d
    }

    /// Back to the first delay after a success.
    pub fn reset(&mut self) {
        self.next = self.initial;
    }
}

/// The facts behind `status`, `pose` and `aps`, updated by the main loop.
#[derive(Debug)]
struct State {
    state: DaemonState,
    scans: u64,
    scan_failures: u64,
    consecutive_failures: u32,
    fixes: u64,
    no_fixes: u64,
    last_fix: Option<FixReport>,
    last_error: Option<(String, Instant)>,
    aps: Vec<ApInfo>,
    map: MapIdentity,
    reloads: u32,
    reload_failures: u32,
}

/// State shared between the loop and the socket threads.
struct Shared {
    started: Instant,
    source: String,
    window_s: f64,
    method: String,
    service: String,
    state: Mutex<State>,
    watchers: Mutex<Vec<Sender<Arc<serde_json::Value>>>>,
    ctl: Sender<Ctl>,
    clients: AtomicU32,
    overwritten: Arc<AtomicU64>,
    /// The nl80211 source's channel plan (None for replay and simulation).
    planner: Option<Arc<Mutex<ScanPlanner>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding the lock leaves plain counters behind; keep serving them.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Shared {
    fn map_info(&self, st: &State) -> MapInfo {
        MapInfo {
            path: st.map.path.clone(),
            hash: st.map.hash_hex(),
            aps: st.map.aps,
            bssids: st.map.bssids,
            levels: st.map.levels.clone(),
            reloads: st.reloads,
            reload_failures: st.reload_failures,
        }
    }

    fn status_info(&self) -> StatusInfo {
        let st = lock(&self.state);
        StatusInfo {
            state: st.state,
            uptime_s: self.started.elapsed().as_secs_f64(),
            source: self.source.clone(),
            scans: st.scans,
            scan_failures: st.scan_failures,
            consecutive_failures: st.consecutive_failures,
            scans_overwritten: self.overwritten.load(Ordering::Relaxed),
            fixes: st.fixes,
            no_fixes: st.no_fixes,
            last_fix: st.last_fix.clone(),
            last_error: st.last_error.as_ref().map(|(m, t)| ErrorInfo {
                message: m.clone(),
                age_s: t.elapsed().as_secs_f64(),
            }),
            window_s: self.window_s,
            method: self.method.clone(),
            service: self.service.clone(),
            map: self.map_info(&st),
            clients: self.clients.load(Ordering::Relaxed),
            channels: self.planner.as_ref().map(|p| lock(p).info()),
        }
    }

    fn set_error(&self, msg: String) {
        lock(&self.state).last_error = Some((msg, Instant::now()));
    }
}

impl Handler for Shared {
    fn status(&self) -> serde_json::Value {
        serde_json::to_value(self.status_info()).unwrap_or_default()
    }

    fn pose(&self) -> Option<serde_json::Value> {
        let st = lock(&self.state);
        st.last_fix
            .as_ref()
            .and_then(|f| serde_json::to_value(f).ok())
    }

    fn aps(&self) -> serde_json::Value {
        serde_json::to_value(&lock(&self.state).aps).unwrap_or_default()
    }

    fn reload(&self) -> Result<serde_json::Value, String> {
        let (tx, rx) = bounded(1);
        self.ctl
            .send(Ctl::Reload(Some(tx)))
            .map_err(|_| "the daemon is shutting down".to_string())?;
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(info)) => Ok(serde_json::to_value(info).unwrap_or_default()),
            Ok(Err(e)) => Err(e),
            Err(_) => Err("the daemon did not answer the reload in time".to_string()),
        }
    }

    fn watch(&self) -> Receiver<Arc<serde_json::Value>> {
        let (tx, rx) = bounded(WATCH_QUEUE);
        lock(&self.watchers).push(tx);
        rx
    }

    fn set_clients(&self, n: u32) {
        self.clients.store(n, Ordering::Relaxed);
    }
}

/// Opens the scan source once the map is known (the simulated source needs it).
pub type SourceFactory =
    Box<dyn FnOnce(&Arc<dyn Engine>) -> Result<Box<dyn ScanSource>, String> + Send>;

/// Creates the fix sink once the map is loaded.
pub type SinkFactory = Box<dyn FnOnce() -> Result<Box<dyn FixSink>, String> + Send>;

/// Everything the loop needs, assembled by `wifiloc daemon` or `wifiloc demo`.
pub struct Parts {
    /// The validated config.
    pub config: Config,
    /// Loads maps (start-up and reload).
    pub loader: Arc<dyn EngineLoader>,
    /// Opens the scan source.
    pub source: SourceFactory,
    /// Creates where fixes go, on the loop's thread (iceoryx2 ports stay on one thread).
    pub sink: SinkFactory,
    /// Receives every published report (the demo prints them).
    pub observer: Option<Sender<FixReport>>,
    /// Install SIGHUP/SIGTERM/SIGINT handlers.
    pub handle_signals: bool,
    /// Talk to systemd (READY, STATUS, WATCHDOG) when NOTIFY_SOCKET is set.
    pub notify_systemd: bool,
}

/// A way to stop or reload a running daemon from the embedding program.
#[derive(Debug, Clone)]
pub struct DaemonHandle {
    ctl: Sender<Ctl>,
}

impl DaemonHandle {
    /// Asks the loop to shut down.
    pub fn stop(&self) {
        let _ = self.ctl.send(Ctl::Stop);
    }

    /// Asks the loop to re-read the map.
    pub fn reload(&self) {
        let _ = self.ctl.send(Ctl::Reload(None));
    }
}

/// A control channel for [`run`], created first so the embedder can hold the handle.
pub fn control_channel() -> (DaemonHandle, Receiver<Ctl>) {
    let (tx, rx) = unbounded();
    (DaemonHandle { ctl: tx }, rx)
}

fn notify(enabled: bool, states: &[sd_notify::NotifyState<'_>]) {
    if enabled && let Err(e) = sd_notify::notify(states) {
        tracing::debug!(error = %e, "sd_notify failed");
    }
}

fn classify(e: &ScanError) -> FixReason {
    match e {
        ScanError::NoSuchInterface(_) | ScanError::NotWireless(_) | ScanError::NoNl80211 => {
            FixReason::InterfaceDown
        }
        _ => FixReason::ScanFailed,
    }
}

/// Pushes into the bounded scan queue. Live sources drop the oldest entry when it is full
/// (the scanner never waits for the solver); recordings and as-fast-as-possible simulations
/// are `lossless`: they wait, since a replay has no real time to keep up with.
fn push_drop_oldest(
    tx: &Sender<ScanEvent>,
    rx: &Receiver<ScanEvent>,
    mut ev: ScanEvent,
    overwritten: &AtomicU64,
    lossless: Option<&AtomicBool>,
) -> bool {
    if let Some(stop) = lossless {
        loop {
            match tx.send_timeout(ev, Duration::from_millis(100)) {
                Ok(()) => return true,
                Err(crossbeam_channel::SendTimeoutError::Disconnected(_)) => return false,
                Err(crossbeam_channel::SendTimeoutError::Timeout(back)) => {
                    if stop.load(Ordering::Relaxed) {
                        return false;
                    }
                    ev = back;
                }
            }
        }
    }
    loop {
        match tx.try_send(ev) {
            Ok(()) => return true,
            Err(TrySendError::Disconnected(_)) => return false,
            Err(TrySendError::Full(back)) => {
                ev = back;
                if let Ok(ScanEvent::Scan(_)) = rx.try_recv() {
                    overwritten.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }
}

/// The channels of a loaded map, when the engine knows its map (test engines do not).
fn map_channels(engine: &Arc<dyn Engine>) -> Option<MapChannels> {
    engine
        .as_any()
        .downcast_ref::<crate::locate_engine::LocateEngine>()
        .map(|e| e.map_channels().clone())
}

#[allow(clippy::too_many_arguments)]
fn scan_thread(
    mut source: Box<dyn ScanSource>,
    tx: Sender<ScanEvent>,
    rx: Receiver<ScanEvent>,
    stop: Arc<AtomicBool>,
    wake: Receiver<()>,
    overwritten: Arc<AtomicU64>,
    lossless: bool,
    planner: Option<Arc<Mutex<ScanPlanner>>>,
) {
    let lossless = lossless.then_some(&*stop);
    let mut backoff = Backoff::new(Duration::from_secs(16));
    let mut applied: Option<Vec<u32>> = None;
    while !stop.load(Ordering::Relaxed) {
        let kind = planner.as_ref().map(|p| lock(p).next_scan());
        if let Some(k) = &kind
            && applied.as_deref() != Some(k.frequencies())
        {
            source.set_frequencies(k.frequencies());
            applied = Some(k.frequencies().to_vec());
        }
        let t0 = Instant::now();
        let result = source.scan();
        if let (Some(p), Some(k)) = (&planner, &kind) {
            lock(p).scan_done(k, t0.elapsed().as_secs_f64(), result.as_ref());
        }
        let ev = match result {
            Ok(scan) => {
                backoff.reset();
                ScanEvent::Scan(scan)
            }
            Err(ScanError::Exhausted) => {
                push_drop_oldest(&tx, &rx, ScanEvent::Ended, &overwritten, lossless);
                return;
            }
            Err(e) => ScanEvent::Failed {
                reason: classify(&e),
                message: e.to_string(),
                retry_in: backoff.next_delay(),
            },
        };
        let delay = match &ev {
            ScanEvent::Failed { retry_in, .. } => Some(*retry_in),
            _ => None,
        };
        if !push_drop_oldest(&tx, &rx, ev, &overwritten, lossless) {
            return;
        }
        if let Some(d) = delay {
            match wake.recv_timeout(d) {
                Err(RecvTimeoutError::Timeout) => {}
                _ => return,
            }
        }
    }
}

/// Runs the daemon until a stop request (signal or `ctl`); returns once resources are
/// released. Errors only before it is up (map, source, socket).
pub fn run(parts: Parts, handle: DaemonHandle, ctl_rx: Receiver<Ctl>) -> Result<(), DaemonError> {
    let ctl_tx = handle.ctl;
    let Parts {
        config,
        loader,
        source,
        sink,
        observer,
        handle_signals,
        notify_systemd,
    } = parts;

    // Signals first: a SIGTERM during start-up becomes a clean stop once the loop runs.
    let signals = if handle_signals {
        Some(spawn_signal_thread(ctl_tx.clone())?)
    } else {
        None
    };

    let engine = loader.load(&config.map).map_err(DaemonError::Map)?;
    let id = engine.identity().clone();
    tracing::info!(
        map = %id.path, hash = %&id.hash_hex()[..16], aps = id.aps, bssids = id.bssids,
        "map loaded"
    );
    let planner = match &config.source {
        SourceSpec::Nl80211 { channels, .. } => {
            let mut p = ScanPlanner::new(channels.clone());
            if let Some(mc) = map_channels(&engine) {
                p.set_map(mc);
            }
            Some(Arc::new(Mutex::new(p)))
        }
        _ => None,
    };
    let source_desc = config.source.to_string();
    let source = source(&engine).map_err(|msg| DaemonError::Source {
        source_desc: source_desc.clone(),
        msg,
    })?;
    let source_desc = source.describe();
    let mut sink = sink().map_err(DaemonError::Publish)?;

    let overwritten = Arc::new(AtomicU64::new(0));
    let shared = Arc::new(Shared {
        started: Instant::now(),
        source: source_desc.clone(),
        window_s: config.window.as_secs_f64(),
        method: config.method.name().to_string(),
        service: config.service.clone(),
        state: Mutex::new(State {
            state: DaemonState::Starting,
            scans: 0,
            scan_failures: 0,
            consecutive_failures: 0,
            fixes: 0,
            no_fixes: 0,
            last_fix: None,
            last_error: None,
            aps: Vec::new(),
            map: id,
            reloads: 0,
            reload_failures: 0,
        }),
        watchers: Mutex::new(Vec::new()),
        ctl: ctl_tx.clone(),
        clients: AtomicU32::new(0),
        overwritten: overwritten.clone(),
        planner: planner.clone(),
    });

    let stop = Arc::new(AtomicBool::new(false));
    let control = match &config.socket {
        Some(path) => {
            let sock = ControlSocket::bind(path)?;
            tracing::info!(socket = %path.display(), "status socket listening");
            Some(
                sock.serve(shared.clone(), stop.clone())
                    .map_err(|e| DaemonError::Start(format!("control thread: {e}")))?,
            )
        }
        None => None,
    };

    let (scan_tx, scan_rx) = bounded(SCAN_QUEUE);
    let (wake_tx, wake_rx) = bounded::<()>(1);
    let (done_tx, done_rx) = bounded::<()>(1);
    // Recordings and as-fast-as-possible simulations are not live: solve every scan.
    let lossless = match config.source {
        SourceSpec::Replay { .. } => true,
        SourceSpec::Sim { speed, .. } => speed == 0.0,
        SourceSpec::Nl80211 { .. } => false,
    };
    let scan_handle = {
        let (rx, st, ow) = (scan_rx.clone(), stop.clone(), overwritten.clone());
        std::thread::Builder::new()
            .name("wifiloc-scan".into())
            .spawn(move || {
                scan_thread(source, scan_tx, rx, st, wake_rx, ow, lossless, planner);
                let _ = done_tx.send(());
            })
            .map_err(|e| DaemonError::Start(format!("scan thread: {e}")))?
    };

    let mut lp = Loop {
        config: &config,
        loader,
        engine,
        core: Core::new(
            config.window,
            SolveOptions {
                min_aps: config.min_aps,
                method: config.method,
            },
        ),
        shared: shared.clone(),
        sink: &mut *sink,
        observer,
        notify_systemd,
        last_state: DaemonState::Starting,
    };
    notify(
        notify_systemd,
        &[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status(&format!("starting: scanning with {source_desc}")),
        ],
    );
    let channels = shared
        .planner
        .as_ref()
        .map(|p| lock(p).info().describe())
        .unwrap_or_else(|| "chosen by the source".into());
    tracing::info!(source = %source_desc, service = %config.service, window_s = config.window.as_secs_f64(), channels = %channels, "wifiloc daemon running");

    let tick_every = sd_notify::watchdog_enabled()
        .filter(|_| notify_systemd)
        .map(|w| (w / 3).clamp(Duration::from_millis(50), Duration::from_millis(250)))
        .unwrap_or(Duration::from_millis(250));
    let watchdog = notify_systemd && sd_notify::watchdog_enabled().is_some();
    let ticker = crossbeam_channel::tick(tick_every);
    let mut scan_open = true;
    let never = crossbeam_channel::never();

    loop {
        select! {
            recv(if scan_open { &scan_rx } else { &never }) -> ev => match ev {
                Ok(ScanEvent::Scan(s)) => {
                    let mut batch = vec![s];
                    let mut later = Vec::new();
                    while let Some(ev) = (!lossless).then(|| scan_rx.try_recv().ok()).flatten() {
                        match ev {
                            ScanEvent::Scan(s) if later.is_empty() => batch.push(s),
                            other => later.push(other),
                        }
                    }
                    lp.on_scans(batch);
                    for ev in later {
                        match ev {
                            ScanEvent::Scan(s) => lp.on_scans(vec![s]),
                            ScanEvent::Failed { reason, message, retry_in } => lp.on_failure(reason, message, retry_in),
                            ScanEvent::Ended => { lp.on_ended(); scan_open = false; }
                        }
                    }
                }
                Ok(ScanEvent::Failed { reason, message, retry_in }) => lp.on_failure(reason, message, retry_in),
                Ok(ScanEvent::Ended) => {
                    lp.on_ended();
                    scan_open = false;
                }
                Err(_) => {
                    tracing::error!("the scan thread stopped unexpectedly; no new fixes will come");
                    lp.shared.set_error("the scan thread stopped unexpectedly".into());
                    lp.on_ended();
                    scan_open = false;
                }
            },
            recv(ctl_rx) -> m => match m {
                Ok(Ctl::Reload(reply)) => lp.reload(reply),
                Ok(Ctl::Stop) | Err(_) => break,
            },
            recv(ticker) -> _ => {
                lp.sink.maintain();
                if watchdog {
                    notify(true, &[sd_notify::NotifyState::Watchdog]);
                }
            },
        }
    }

    // Clean shutdown: every step is bounded so the whole stays well under 2 s.
    tracing::info!("shutting down");
    lp.set_state(DaemonState::Stopping, "stopping");
    notify(notify_systemd, &[sd_notify::NotifyState::Stopping]);
    stop.store(true, Ordering::SeqCst);
    drop(wake_tx);
    drop(scan_rx);
    if done_rx.recv_timeout(SCAN_JOIN_TIMEOUT).is_ok() {
        let _ = scan_handle.join();
    } else {
        tracing::warn!("a scan is still in progress; not waiting for it");
    }
    if let Some(c) = control {
        let _ = c.join();
    }
    lock(&shared.watchers).clear();
    drop(signals);
    drop(lp);
    drop(sink);
    tracing::info!("stopped");
    Ok(())
}

struct SignalThread {
    handle: signal_hook::iterator::Handle,
    thread: Option<JoinHandle<()>>,
}

impl Drop for SignalThread {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn spawn_signal_thread(ctl: Sender<Ctl>) -> Result<SignalThread, DaemonError> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGHUP, SIGINT, SIGTERM])
        .map_err(|e| DaemonError::Start(format!("signal handlers: {e}")))?;
    let handle = signals.handle();
    let thread = std::thread::Builder::new()
        .name("wifiloc-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                let msg = if sig == SIGHUP {
                    tracing::info!("SIGHUP: reloading the map");
                    Ctl::Reload(None)
                } else {
                    tracing::info!(signal = sig, "termination requested");
                    Ctl::Stop
                };
                if ctl.send(msg).is_err() {
                    return;
                }
            }
        })
        .map_err(|e| DaemonError::Start(format!("signal thread: {e}")))?;
    Ok(SignalThread {
        handle,
        thread: Some(thread),
    })
}

/// The main loop's state; methods are the reactions to events.
struct Loop<'a> {
    config: &'a Config,
    loader: Arc<dyn EngineLoader>,
    engine: Arc<dyn Engine>,
    core: Core,
    shared: Arc<Shared>,
    sink: &'a mut dyn FixSink,
    observer: Option<Sender<FixReport>>,
    notify_systemd: bool,
    last_state: DaemonState,
}

impl Loop<'_> {
    /// Records the state; systemd's STATUS line follows state changes and, while running,
    /// every fix (one datagram per window).
    fn set_state(&mut self, s: DaemonState, status_line: &str) {
        lock(&self.shared.state).state = s;
        if s != self.last_state || s == DaemonState::Running {
            self.last_state = s;
            notify(
                self.notify_systemd,
                &[sd_notify::NotifyState::Status(status_line)],
            );
        }
    }

    fn on_scans(&mut self, batch: Vec<scanner::Scan>) {
        let n = batch.len() as u64;
        let recovered = {
            let mut st = lock(&self.shared.state);
            st.scans += n;
            let was = st.consecutive_failures;
            st.consecutive_failures = 0;
            was > 0
        };
        if recovered {
            tracing::info!("scans are working again");
        }
        let p = self.core.on_scans(batch, &*self.engine, Stamps::now());
        let line = format!("running: {}", describe(&p.report));
        self.set_state(DaemonState::Running, &line);
        self.publish(p);
    }

    fn on_failure(&mut self, reason: FixReason, message: String, retry_in: Duration) {
        let n = {
            let mut st = lock(&self.shared.state);
            st.scan_failures += 1;
            st.consecutive_failures += 1;
            st.consecutive_failures
        };
        // Operators see the first failure and then every power of two, not one line per retry.
        if n.is_power_of_two() {
            tracing::warn!(
                failures = n,
                retry_in_s = retry_in.as_secs_f64(),
                "scan failed: {message}; retrying"
            );
        } else {
            tracing::debug!(failures = n, "scan failed: {message}");
        }
        self.shared.set_error(message.clone());
        let line = format!(
            "degraded: {message} (retry in {:.1} s)",
            retry_in.as_secs_f64()
        );
        self.set_state(DaemonState::Degraded, &line);
        let p = self
            .core
            .on_scan_error(reason, message, &*self.engine, Stamps::now());
        self.publish(p);
    }

    fn on_ended(&mut self) {
        if self.last_state != DaemonState::SourceEnded {
            tracing::info!("the scan source has no more scans; still serving the last fix");
            self.set_state(
                DaemonState::SourceEnded,
                "source ended: serving the last fix",
            );
        }
    }

    fn publish(&mut self, p: Published) {
        if let Err(e) = self.sink.publish(&p.msg) {
            tracing::warn!("publishing fix {} failed: {e}", p.msg.seq);
            self.shared.set_error(format!("publish: {e}"));
        }
        match p.msg.status() {
            Ok(FixStatus::NoFix) => {
                tracing::debug!(seq = p.msg.seq, reason = %p.report.fix.reason, "no fix")
            }
            _ => tracing::debug!(
                seq = p.msg.seq,
                x = p.msg.x_m,
                y = p.msg.y_m,
                level = p.msg.level,
                "fix"
            ),
        }
        let value = Arc::new(serde_json::to_value(&p.report).unwrap_or_default());
        lock(&self.shared.watchers).retain(|w| match w.try_send(value.clone()) {
            Ok(()) | Err(TrySendError::Full(_)) => true,
            Err(TrySendError::Disconnected(_)) => false,
        });
        {
            let mut st = lock(&self.shared.state);
            if p.msg.has_position() {
                st.fixes += 1;
            } else {
                st.no_fixes += 1;
            }
            st.aps = p.aps;
            st.last_fix = Some(p.report.clone());
        }
        if let Some(o) = &self.observer {
            let _ = o.try_send(p.report);
        }
    }

    fn reload(&mut self, reply: Option<Sender<Result<MapInfo, String>>>) {
        let path: PathBuf = self.config.map.clone();
        notify(self.notify_systemd, &[sd_notify::NotifyState::Reloading]);
        if let Ok(m) = sd_notify::NotifyState::monotonic_usec_now() {
            notify(self.notify_systemd, &[m]);
        }
        let result = match self.loader.load(&path) {
            Ok(engine) => {
                let id = engine.identity().clone();
                tracing::info!(map = %id.path, hash = %&id.hash_hex()[..16], aps = id.aps, "map reloaded");
                if let (Some(p), Some(mc)) = (&self.shared.planner, map_channels(&engine)) {
                    // Logs the new channel plan; the scan thread picks it up at its next scan.
                    lock(p).set_map(mc);
                }
                self.engine = engine;
                let mut st = lock(&self.shared.state);
                st.map = id;
                st.reloads += 1;
                Ok(self.shared.map_info(&st))
            }
            Err(e) => {
                tracing::error!("reload rejected, keeping the old map: {e}");
                let msg = format!("reload rejected, old map kept: {e}");
                {
                    let mut st = lock(&self.shared.state);
                    st.reload_failures += 1;
                }
                self.shared.set_error(msg.clone());
                Err(msg)
            }
        };
        notify(self.notify_systemd, &[sd_notify::NotifyState::Ready]);
        if let Some(r) = reply {
            let _ = r.send(result);
        }
    }
}

/// One short line about a fix, for sd-notify STATUS and logs.
pub fn describe(r: &FixReport) -> String {
    let f = &r.fix;
    match (f.x, f.y) {
        (Some(x), Some(y)) if f.status != "no_fix" => format!(
            "{} #{} at ({x:.1}, {y:.1}) level {}{} from {} APs",
            f.status,
            f.seq,
            f.level,
            if f.area.is_empty() {
                String::new()
            } else {
                format!(" in {}", f.area)
            },
            f.aps_used
        ),
        _ => format!(
            "no fix #{} ({}{})",
            f.seq,
            f.reason,
            r.detail
                .as_ref()
                .map(|d| format!(": {d}"))
                .unwrap_or_default()
        ),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::config::{LogFormat, Method};
    use crate::engine::EngineLoader;
    use crate::window::tests::{ToyEngine, scan};
    use std::path::Path;

    #[test]
    fn backoff_doubles_to_cap_and_resets() {
        let mut b = Backoff::new(Duration::from_secs(4));
        let d: Vec<_> = (0..6).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(d, vec![500, 1000, 2000, 4000, 4000, 4000]);
        b.reset();
        assert_eq!(b.next_delay().as_millis(), 500);
    }

    struct ToyLoader;
    impl EngineLoader for ToyLoader {
        fn load(&self, path: &Path) -> Result<Arc<dyn Engine>, String> {
            match std::fs::read_to_string(path) {
                Ok(s) if s.starts_with("ok") => Ok(Arc::new(ToyEngine::new())),
                Ok(_) => Err(format!("{}: not a map", path.display())),
                Err(e) => Err(format!("{}: {e}", path.display())),
            }
        }
    }

    /// Scans from a script: Ok scans, errors, then end.
    struct Script(std::collections::VecDeque<Result<scanner::Scan, ScanError>>);
    impl ScanSource for Script {
        fn scan(&mut self) -> Result<scanner::Scan, ScanError> {
            std::thread::sleep(Duration::from_millis(5));
            self.0.pop_front().unwrap_or(Err(ScanError::Exhausted))
        }
        fn describe(&self) -> String {
            "script".into()
        }
    }

    struct VecSink(Arc<Mutex<Vec<PoseFix>>>);
    impl FixSink for VecSink {
        fn publish(&mut self, msg: &PoseFix) -> Result<(), String> {
            lock(&self.0).push(*msg);
            Ok(())
        }
    }

    #[test]
    fn loop_publishes_degrades_recovers_reloads_and_stops() {
        let dir = tempfile::tempdir().unwrap();
        let map = dir.path().join("m.osm");
        std::fs::write(&map, "ok").unwrap();
        let all = [(0, -40.0), (1, -40.0), (2, -40.0), (3, -40.0)];
        let script: std::collections::VecDeque<_> = vec![
            Ok(scan(1.0, &all)),
            Err(ScanError::NoSuchInterface("wlan9".into())),
            Ok(scan(2.0, &all)),
            Ok(scan(9.0, &all)),
        ]
        .into();
        let published = Arc::new(Mutex::new(Vec::new()));
        let (obs_tx, obs_rx) = unbounded();
        let config = Config {
            map: map.clone(),
            survey: None,
            source: SourceSpec::Sim {
                seed: 1,
                speed: 0.0,
            },
            window: Duration::from_secs(4),
            min_aps: 3,
            method: Method::Robust,
            service: "test/x".into(),
            socket: Some(dir.path().join("s.sock")),
            log_format: LogFormat::Human,
            shm_group: shm_protocol::GroupSharing::default(),
            warnings: vec![],
        };
        let (handle, rx) = control_channel();
        let parts = Parts {
            config,
            loader: Arc::new(ToyLoader),
            source: Box::new(move |_| Ok(Box::new(Script(script)) as Box<dyn ScanSource>)),
            sink: {
                let p = published.clone();
                Box::new(move || Ok(Box::new(VecSink(p)) as Box<dyn FixSink>))
            },
            observer: Some(obs_tx),
            handle_signals: false,
            notify_systemd: false,
        };
        let sock = dir.path().join("s.sock");
        let h2 = handle.clone();
        let t = std::thread::spawn(move || run(parts, h2, rx));
        let mut reports = Vec::new();
        for _ in 0..4 {
            reports.push(obs_rx.recv_timeout(Duration::from_secs(20)).unwrap());
        }
        let st: Vec<_> = reports
            .iter()
            .map(|r| (r.fix.status.as_str(), r.fix.reason.as_str()))
            .collect();
        assert_eq!(
            st,
            vec![
                ("fix", "ok"),
                ("no_fix", "interface_down"),
                ("degraded", "scan_failed"),
                ("fix", "ok")
            ]
        );
        // The socket answers while running: reload good, then bad (old map kept).
        let mut c = crate::control::Client::connect(&sock, Duration::from_secs(20)).unwrap();
        let s = c
            .request(crate::proto::Command::Status)
            .unwrap()
            .result
            .unwrap();
        let s: StatusInfo = serde_json::from_value(s).unwrap();
        assert_eq!(s.scans, 3);
        assert_eq!(s.scan_failures, 1);
        assert_eq!(s.fixes, 3);
        assert_eq!(s.no_fixes, 1);
        assert!(s.last_error.unwrap().message.contains("wlan9"));
        assert!(c.request(crate::proto::Command::Reload).unwrap().ok);
        std::fs::write(&map, "garbage").unwrap();
        let r = c.request(crate::proto::Command::Reload).unwrap();
        assert_eq!(r.error.unwrap().code, crate::proto::ErrorCode::ReloadFailed);
        let mut s: StatusInfo;
        let mut tries = 0;
        loop {
            let v = c
                .request(crate::proto::Command::Status)
                .unwrap()
                .result
                .unwrap();
            s = serde_json::from_value(v).unwrap();
            tries += 1;
            if s.state == DaemonState::SourceEnded || tries > 500 {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!((s.map.reloads, s.map.reload_failures), (1, 1));
        assert_eq!(s.state, DaemonState::SourceEnded);
        let aps = c
            .request(crate::proto::Command::Aps)
            .unwrap()
            .result
            .unwrap();
        assert_eq!(aps.as_array().unwrap().len(), 4);
        handle.stop();
        t.join().unwrap().unwrap();
        assert_eq!(lock(&published).len(), 4);
        assert!(!sock.exists());
    }

    /// Scans that record which channels the daemon asked for before each one.
    struct FreqScript {
        asked: Arc<Mutex<Vec<Vec<u32>>>>,
        current: Vec<u32>,
        left: u32,
    }
    impl ScanSource for FreqScript {
        fn scan(&mut self) -> Result<scanner::Scan, ScanError> {
            std::thread::sleep(Duration::from_millis(2));
            if self.left == 0 {
                return Err(ScanError::Exhausted);
            }
            self.left -= 1;
            lock(&self.asked).push(self.current.clone());
            use crate::channels::tests::{A, B, C, scan_of};
            Ok(scan_of(&[(A, 5180), (B, 5200), (C, 5240)]))
        }
        fn describe(&self) -> String {
            "freq script".into()
        }
        fn set_frequencies(&mut self, mhz: &[u32]) -> bool {
            self.current = mhz.to_vec();
            true
        }
    }

    #[test]
    fn map_channels_drive_the_scans_show_in_status_and_follow_reloads() {
        use crate::channels::tests::{A, B, C, map_xml};
        use crate::channels::{ChannelMode, ChannelsInfo};
        let dir = tempfile::tempdir().unwrap();
        let map = dir.path().join("m.osm");
        let tagged = |f: [&'static str; 3]| {
            map_xml(
                &[
                    (-1, "a", &[A], &[("osmAG:WIFI:Frequency:5180", f[0])]),
                    (-2, "b", &[B], &[("osmAG:WIFI:Frequency:5200", f[1])]),
                    (-3, "c", &[C], &[("osmAG:WIFI:Frequency:5220", f[2])]),
                ],
                &[],
            )
        };
        std::fs::write(&map, tagged(["5180", "5200", "5220"])).unwrap();
        let asked = Arc::new(Mutex::new(Vec::new()));
        let config = Config {
            map: map.clone(),
            survey: None,
            source: SourceSpec::Nl80211 {
                interface: "wlan0".into(),
                channels: ChannelMode::Map { full_scan_every: 3 },
            },
            window: Duration::from_secs(4),
            min_aps: 3,
            method: Method::Robust,
            service: "test/x".into(),
            socket: Some(dir.path().join("s.sock")),
            log_format: LogFormat::Human,
            shm_group: shm_protocol::GroupSharing::default(),
            warnings: vec![],
        };
        let (handle, rx) = control_channel();
        let (obs_tx, obs_rx) = unbounded();
        let a2 = asked.clone();
        let parts = Parts {
            config,
            loader: Arc::new(crate::locate_engine::LocateLoader {
                min_aps: 3,
                method: Method::Robust,
                survey: None,
            }),
            source: Box::new(move |_| {
                Ok(Box::new(FreqScript {
                    asked: a2,
                    current: vec![],
                    left: 8,
                }) as Box<dyn ScanSource>)
            }),
            sink: Box::new(|| {
                Ok(Box::new(VecSink(Arc::new(Mutex::new(Vec::new())))) as Box<dyn FixSink>)
            }),
            observer: Some(obs_tx),
            handle_signals: false,
            notify_systemd: false,
        };
        let sock = dir.path().join("s.sock");
        let h2 = handle.clone();
        let t = std::thread::spawn(move || run(parts, h2, rx));
        for _ in 0..8 {
            obs_rx.recv_timeout(Duration::from_secs(30)).unwrap();
        }
        let lim = vec![5180, 5200, 5220];
        // Three limited scans, then a full one, which hears C on 5240: learned from then on.
        let learned = vec![5180, 5200, 5220, 5240];
        assert_eq!(
            *lock(&asked),
            vec![
                lim.clone(),
                lim.clone(),
                lim.clone(),
                vec![],
                learned.clone(),
                learned.clone(),
                learned.clone(),
                vec![]
            ]
        );
        let mut c = crate::control::Client::connect(&sock, Duration::from_secs(20)).unwrap();
        let status = |c: &mut crate::control::Client| -> ChannelsInfo {
            let v = c
                .request(crate::proto::Command::Status)
                .unwrap()
                .result
                .unwrap();
            let s: StatusInfo = serde_json::from_value(v).unwrap();
            s.channels.unwrap()
        };
        let ch = status(&mut c);
        assert_eq!(ch.mode, "map");
        assert_eq!(ch.scanning_mhz, learned);
        assert_eq!(ch.learned_mhz, vec![5240]);
        assert_eq!((ch.limited_scans, ch.full_scans), (6, 2));
        assert!(ch.mean_limited_scan_s.is_some() && ch.mean_full_scan_s.is_some());
        // A reload recomputes the list (and forgets what the old one learned); an AP without
        // a channel makes it a full scan with the reason.
        std::fs::write(&map, tagged(["5180", "5200", "2462"])).unwrap();
        assert!(c.request(crate::proto::Command::Reload).unwrap().ok);
        let ch = status(&mut c);
        assert_eq!(ch.scanning_mhz, vec![2462, 5180, 5200]);
        assert!(ch.learned_mhz.is_empty());
        std::fs::write(&map, tagged(["5180", "5200", "5G"])).unwrap();
        assert!(c.request(crate::proto::Command::Reload).unwrap().ok);
        let ch = status(&mut c);
        assert!(ch.all_channels && ch.scanning_mhz.is_empty(), "{ch:?}");
        assert!(
            ch.reason.contains("AP node -3 (c): only band tags (5G)"),
            "{ch:?}"
        );
        handle.stop();
        t.join().unwrap().unwrap();
    }

    #[test]
    fn bad_map_fails_before_start() {
        let dir = tempfile::tempdir().unwrap();
        let map = dir.path().join("m.osm");
        std::fs::write(&map, "garbage").unwrap();
        let config = Config {
            map,
            survey: None,
            source: SourceSpec::Sim {
                seed: 1,
                speed: 0.0,
            },
            window: Duration::from_secs(4),
            min_aps: 3,
            method: Method::Robust,
            service: "test/x".into(),
            socket: Some(dir.path().join("s.sock")),
            log_format: LogFormat::Human,
            shm_group: shm_protocol::GroupSharing::default(),
            warnings: vec![],
        };
        let (handle, rx) = control_channel();
        let parts = Parts {
            config,
            loader: Arc::new(ToyLoader),
            source: Box::new(|_| Err("unused".into())),
            sink: Box::new(|| Err("unused".into())),
            observer: None,
            handle_signals: false,
            notify_systemd: false,
        };
        let e = run(parts, handle, rx).unwrap_err();
        assert!(e.to_string().contains("not a map"), "{e}");
        assert!(!dir.path().join("s.sock").exists());
    }
}
