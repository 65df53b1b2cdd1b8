//! The real kernel: scans over nl80211 generic netlink (neli sockets and message framing,
//! attribute bytes parsed by [`crate::wire`]).
//!
//! One scan: drain stale events → note CLOCK_BOOTTIME → TRIGGER_SCAN (wildcard SSID or
//! passive, optional frequency list, FLUSH where supported) → wait on the already-joined
//! `scan` multicast group for NEW_SCAN_RESULTS / SCAN_ABORTED of our ifindex → GET_SCAN dump
//! → drop entries last seen before the trigger (the kernel caches BSSes for ~30 s).

use std::ffi::CString;
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use neli::consts::nl::{NlmF, Nlmsg};
use neli::consts::socket::NlFamily;
use neli::err::SocketError;
use neli::genl::{AttrTypeBuilder, Genlmsghdr, GenlmsghdrBuilder, Nlattr, NlattrBuilder};
use neli::nl::{NlPayload, NlmsghdrBuilder};
use neli::socket::synchronous::NlSocketHandle;
use neli::types::{Buffer, GenlBuffer};
use neli::utils::Groups;
use neli::{Size, ToBytes};

use crate::wire::{self, attr, cmd};
use crate::{Bss, Provenance, Scan, ScanError, ScanSource, clock};

/// What to ask the kernel for; defaults suit a robot (all channels, active, flushed).
#[derive(Debug, Clone, PartialEq)]
pub struct ScanOptions {
    /// Channels to scan, MHz; empty = every channel the regulatory domain allows. Limiting
    /// them makes a scan much faster (hwsim: 5 s → 0.3 s).
    pub frequencies_mhz: Vec<u32>,
    /// Passive scan (listen for beacons, send no probe requests).
    pub passive: bool,
    /// Ask the kernel to flush cached BSS entries this scan did not see.
    pub flush: bool,
    /// How long to wait for one scan (and for any netlink reply) before giving up.
    pub timeout: Duration,
}

impl Default for ScanOptions {
    fn default() -> Self {
        ScanOptions {
            frequencies_mhz: Vec::new(),
            passive: false,
            flush: true,
            timeout: Duration::from_secs(15),
        }
    }
}

/// How long cached results stay in the kernel; the oldest foreign results we accept.
const KERNEL_CACHE_MS: u64 = 30_000;
/// Slack for SEEN_MS_AGO's jiffy rounding when comparing with the trigger time.
const AGE_SLACK_NS: u64 = 20_000_000;
/// Generic netlink controller family id (GENL_ID_CTRL).
const GENL_ID_CTRL: u16 = 0x10;
/// CTRL_CMD_GETFAMILY.
const CTRL_CMD_GETFAMILY: u8 = 3;
/// CTRL_ATTR_FAMILY_NAME.
const CTRL_ATTR_FAMILY_NAME: u16 = 2;

/// Why a request failed: the kernel's errno, or a local problem already phrased as ScanError.
#[derive(Debug)]
enum ReqError {
    Errno(i32),
    Local(ScanError),
}

impl From<ScanError> for ReqError {
    fn from(e: ScanError) -> Self {
        ReqError::Local(e)
    }
}

/// How waiting for the end of a scan ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Wait {
    Done,
    Aborted,
    TimedOut,
}

/// What the scanner does after TRIGGER_SCAN failed with `errno` (pure, so it is tested).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TriggerFailure {
    /// EBUSY: another scan is running; wait for its results.
    Busy,
    /// EPERM/EACCES: no CAP_NET_ADMIN; fall back to dump-only.
    NotPermitted,
    /// EOPNOTSUPP/EINVAL: retry without scan flags (old kernel or driver without FLUSH).
    FlagsUnsupported,
    /// ENETDOWN: the interface is down.
    Down,
    /// ENODEV: the interface vanished or is not wireless.
    NoDevice,
    /// Anything else: report it.
    Other,
}

/// Classifies a TRIGGER_SCAN errno.
pub fn classify_trigger_errno(errno: i32) -> TriggerFailure {
    match errno {
        libc::EBUSY => TriggerFailure::Busy,
        libc::EPERM | libc::EACCES => TriggerFailure::NotPermitted,
        libc::EOPNOTSUPP | libc::EINVAL => TriggerFailure::FlagsUnsupported,
        libc::ENETDOWN => TriggerFailure::Down,
        libc::ENODEV => TriggerFailure::NoDevice,
        _ => TriggerFailure::Other,
    }
}

fn errno_text(errno: i32) -> String {
    std::io::Error::from_raw_os_error(errno).to_string()
}

fn sock_err(what: &str, e: SocketError) -> ScanError {
    ScanError::Netlink(format!("{what}: {e}"))
}

/// Keeps entries last seen at or after `cutoff_ns` (CLOCK_BOOTTIME), using LAST_SEEN_BOOTTIME
/// where the kernel gives it, else `dump_ns − SEEN_MS_AGO` with a jiffy of slack.
/// Returns (kept, number dropped).
pub fn keep_fresh(bss: Vec<Bss>, cutoff_ns: u64, dump_ns: u64) -> (Vec<Bss>, usize) {
    let before = bss.len();
    let kept: Vec<Bss> = bss
        .into_iter()
        .filter(|b| match b.last_seen_boottime_ns {
            Some(t) => t >= cutoff_ns,
            None => {
                let seen = dump_ns.saturating_sub(u64::from(b.age_ms) * 1_000_000);
                seen + AGE_SLACK_NS >= cutoff_ns
            }
        })
        .collect();
    let dropped = before - kept.len();
    (kept, dropped)
}

/// Rewrites `age_ms` relative to the scan's completion (`done_ns`) instead of the dump.
pub fn ages_relative_to(bss: &mut [Bss], done_ns: u64, dump_ns: u64) {
    let lag_ms = u32::try_from(dump_ns.saturating_sub(done_ns) / 1_000_000).unwrap_or(u32::MAX);
    for b in bss {
        b.age_ms = match b.last_seen_boottime_ns {
            Some(t) => u32::try_from(done_ns.saturating_sub(t) / 1_000_000).unwrap_or(u32::MAX),
            None => b.age_ms.saturating_sub(lag_ms),
        };
    }
}

/// Decides whether a scan event ends our wait: only events of `ifindex`, and (until
/// `started`) only after the TRIGGER_SCAN notification, which sets `started`.
fn scan_end(ev: wire::ScanEvent, ifindex: u32, started: &mut bool) -> Option<Wait> {
    if ev.ifindex != Some(ifindex) {
        return None;
    }
    match ev.cmd {
        cmd::TRIGGER_SCAN => {
            *started = true;
            None
        }
        cmd::NEW_SCAN_RESULTS | cmd::SCAN_ABORTED if !*started => {
            tracing::debug!(
                "ifindex {ifindex}: ignoring the end of a scan from before our trigger"
            );
            None
        }
        cmd::NEW_SCAN_RESULTS => Some(Wait::Done),
        cmd::SCAN_ABORTED => Some(Wait::Aborted),
        _ => None,
    }
}

/// A scan source on one wireless interface of the running kernel.
pub struct Nl80211Source {
    ifname: String,
    ifindex: u32,
    family: u16,
    req: NlSocketHandle,
    events: NlSocketHandle,
    seq: u32,
    opts: ScanOptions,
    /// No CAP_NET_ADMIN: only read results other programs' scans leave behind.
    dump_only: bool,
    flags_supported: bool,
    /// Dump-only mode: newest last-seen time already returned.
    foreign_cutoff_ns: Option<u64>,
}

impl std::fmt::Debug for Nl80211Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Nl80211Source")
            .field("ifname", &self.ifname)
            .field("ifindex", &self.ifindex)
            .field("family", &self.family)
            .field("dump_only", &self.dump_only)
            .finish()
    }
}

fn nla<P: Size + ToBytes>(kind: u16, payload: P) -> Result<Nlattr<u16, Buffer>, ScanError> {
    let t = AttrTypeBuilder::default()
        .nla_type(kind)
        .build()
        .map_err(|e| ScanError::Netlink(format!("building attribute {kind}: {e}")))?;
    NlattrBuilder::default()
        .nla_type(t)
        .nla_payload(payload)
        .build()
        .map_err(|e| ScanError::Netlink(format!("building attribute {kind}: {e}")))
}

fn nest(
    outer: Nlattr<u16, Buffer>,
    inner: &Nlattr<u16, Buffer>,
) -> Result<Nlattr<u16, Buffer>, ScanError> {
    outer
        .nest(inner)
        .map_err(|e| ScanError::Netlink(format!("building nested attribute: {e}")))
}

/// Waits until `fd` is readable or `deadline` passes; Ok(false) on timeout.
fn wait_readable(fd: i32, deadline: Instant) -> Result<bool, ScanError> {
    loop {
        let now = Instant::now();
        let ms = if now >= deadline {
            0
        } else {
            i32::try_from((deadline - now).as_millis().max(1)).unwrap_or(i32::MAX)
        };
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `p` is one valid pollfd and we pass a count of 1.
        let r = unsafe { libc::poll(&mut p, 1, ms) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(ScanError::Netlink(format!("poll on netlink socket: {e}")));
        }
        if r > 0 {
            return Ok(true);
        }
        if ms == 0 || Instant::now() >= deadline {
            return Ok(false);
        }
    }
}

fn connect(what: &str) -> Result<NlSocketHandle, ScanError> {
    NlSocketHandle::connect(NlFamily::Generic, None, Groups::empty()).map_err(|e| {
        ScanError::Netlink(format!(
            "cannot open a generic netlink socket ({what}): {e}"
        ))
    })
}

impl Nl80211Source {
    /// Opens `ifname`: resolves nl80211 and its `scan` group, checks the interface is wireless,
    /// and joins the group (before any trigger, so no result event can be missed).
    pub fn open(ifname: &str, opts: ScanOptions) -> Result<Nl80211Source, ScanError> {
        let req = connect("requests")?;
        let mut src = Nl80211Source {
            ifname: ifname.to_string(),
            ifindex: 0,
            family: 0,
            events: connect("scan events")?,
            req,
            seq: 1,
            opts,
            dump_only: false,
            flags_supported: true,
            foreign_cutoff_ns: None,
        };
        let fam = src.resolve_family()?;
        src.family = fam.id;
        let group = fam
            .groups
            .iter()
            .find(|(n, _)| n == "scan")
            .map(|(_, id)| *id)
            .ok_or_else(|| {
                ScanError::Netlink("nl80211 has no \"scan\" multicast group".to_string())
            })?;
        src.ifindex = ifindex_of(ifname)?;
        src.check_wireless()?;
        src.events
            .add_mcast_membership(Groups::new_groups(&[group]))
            .map_err(|e| sock_err("joining the nl80211 scan multicast group", e))?;
        tracing::debug!(
            ifname,
            ifindex = src.ifindex,
            family = src.family,
            group,
            "nl80211 ready"
        );
        Ok(src)
    }

    /// True once TRIGGER_SCAN was refused (no CAP_NET_ADMIN): scans are then other programs'
    /// results, marked [`Provenance::Foreign`].
    pub fn is_dump_only(&self) -> bool {
        self.dump_only
    }

    /// The interface index scans run on.
    pub fn ifindex(&self) -> u32 {
        self.ifindex
    }

    fn next_seq(&mut self) -> u32 {
        self.seq = self.seq.wrapping_add(1).max(1);
        self.seq
    }

    /// Sends one request and collects its reply payloads (generic netlink bytes) until the
    /// ACK / DONE. Returns whether a dump was interrupted (NLM_F_DUMP_INTR).
    fn request(
        &mut self,
        nl_type: u16,
        genl_cmd: u8,
        version: u8,
        flags: NlmF,
        attrs: Vec<Nlattr<u16, Buffer>>,
    ) -> Result<(Vec<Vec<u8>>, bool), ReqError> {
        let seq = self.next_seq();
        let genl: Genlmsghdr<u8, u16> = GenlmsghdrBuilder::default()
            .cmd(genl_cmd)
            .version(version)
            .attrs(attrs.into_iter().collect::<GenlBuffer<u16, Buffer>>())
            .build()
            .map_err(|e| ScanError::Netlink(format!("building request: {e}")))?;
        let msg = NlmsghdrBuilder::default()
            .nl_type(nl_type)
            .nl_flags(flags | NlmF::REQUEST)
            .nl_seq(seq)
            .nl_payload(NlPayload::Payload(genl))
            .build()
            .map_err(|e| ScanError::Netlink(format!("building request: {e}")))?;
        self.req
            .send(&msg)
            .map_err(|e| sock_err("sending a netlink request", e))?;
        let deadline = Instant::now() + self.opts.timeout;
        let mut out = Vec::new();
        let mut interrupted = false;
        loop {
            if !wait_readable(self.req.as_raw_fd(), deadline)? {
                return Err(ScanError::Netlink(format!(
                    "no netlink reply within {} ms",
                    self.opts.timeout.as_millis()
                ))
                .into());
            }
            let (iter, _) = self
                .req
                .recv::<u16, Buffer>()
                .map_err(|e| sock_err("receiving a netlink reply", e))?;
            for m in iter {
                let m = m.map_err(|e| sock_err("decoding a netlink reply", e))?;
                if *m.nl_seq() != seq {
                    continue;
                }
                if m.nl_flags().contains(NlmF::DUMP_INTR) {
                    interrupted = true;
                }
                let ty = *m.nl_type();
                match m.nl_payload() {
                    NlPayload::Err(e) => return Err(ReqError::Errno(-*e.error())),
                    NlPayload::Ack(_) => return Ok((out, interrupted)),
                    NlPayload::DumpExtAck(e) => {
                        if *e.error() != 0 {
                            return Err(ReqError::Errno(-*e.error()));
                        }
                        return Ok((out, interrupted));
                    }
                    NlPayload::Empty => {
                        if ty == u16::from(Nlmsg::Done) {
                            return Ok((out, interrupted));
                        }
                    }
                    NlPayload::Payload(p) => {
                        if ty == u16::from(Nlmsg::Done) {
                            return Ok((out, interrupted));
                        }
                        out.push(p.as_ref().to_vec());
                    }
                }
            }
        }
    }

    fn resolve_family(&mut self) -> Result<wire::FamilyInfo, ScanError> {
        let a = nla(CTRL_ATTR_FAMILY_NAME, "nl80211")?;
        match self.request(GENL_ID_CTRL, CTRL_CMD_GETFAMILY, 2, NlmF::ACK, vec![a]) {
            Ok((msgs, _)) => {
                let first = msgs.first().ok_or_else(|| {
                    ScanError::Netlink("the netlink controller sent no family reply".into())
                })?;
                wire::parse_family(first)
                    .map_err(|e| ScanError::Netlink(format!("nl80211 family reply: {e}")))
            }
            Err(ReqError::Errno(libc::ENOENT)) => Err(ScanError::NoNl80211),
            Err(ReqError::Errno(e)) => Err(ScanError::Netlink(format!(
                "resolving the nl80211 family: {}",
                errno_text(e)
            ))),
            Err(ReqError::Local(e)) => Err(e),
        }
    }

    fn check_wireless(&mut self) -> Result<(), ScanError> {
        let a = nla(attr::IFINDEX, self.ifindex)?;
        match self.request(self.family, cmd::GET_INTERFACE, 1, NlmF::ACK, vec![a]) {
            Ok(_) => Ok(()),
            Err(ReqError::Errno(libc::ENODEV)) => Err(ScanError::NotWireless(self.ifname.clone())),
            Err(ReqError::Errno(e)) => Err(ScanError::Netlink(format!(
                "GET_INTERFACE {}: {}",
                self.ifname,
                errno_text(e)
            ))),
            Err(ReqError::Local(e)) => Err(e),
        }
    }

    fn trigger(&mut self) -> Result<(), ReqError> {
        let mut attrs = vec![nla(attr::IFINDEX, self.ifindex)?];
        if !self.opts.passive {
            // One empty SSID = wildcard probe request = active scan.
            let outer = nla(attr::SCAN_SSIDS, Vec::<u8>::new())?;
            attrs.push(nest(outer, &nla(1, Vec::<u8>::new())?)?);
        }
        if !self.opts.frequencies_mhz.is_empty() {
            let mut outer = nla(attr::SCAN_FREQUENCIES, Vec::<u8>::new())?;
            for (i, f) in self.opts.frequencies_mhz.clone().into_iter().enumerate() {
                let idx = u16::try_from(i)
                    .map_err(|_| ScanError::Netlink("too many scan frequencies".into()))?;
                outer = nest(outer, &nla(idx, f)?)?;
            }
            attrs.push(outer);
        }
        if self.opts.flush && self.flags_supported {
            attrs.push(nla(attr::SCAN_FLAGS, wire::SCAN_FLAG_FLUSH)?);
        }
        self.request(self.family, cmd::TRIGGER_SCAN, 1, NlmF::ACK, attrs)
            .map(|_| ())
    }

    /// Discards queued events so an old NEW_SCAN_RESULTS cannot end our wait early.
    fn drain_events(&mut self) -> Result<(), ScanError> {
        while wait_readable(self.events.as_raw_fd(), Instant::now())? {
            match self.events.recv::<u16, Buffer>() {
                Ok((iter, _)) => iter.for_each(drop),
                Err(e) => tracing::debug!("draining scan events: {e}"),
            }
        }
        Ok(())
    }

    /// Waits for NEW_SCAN_RESULTS or SCAN_ABORTED on our interface. With `after_start`, only
    /// an end that follows the TRIGGER_SCAN notification of our own trigger counts: cfg80211
    /// frees the previous scan before it multicasts that scan's NEW_SCAN_RESULTS, so an old
    /// scan's end can reach the queue between our drain and our trigger.
    fn wait_scan_end(&mut self, deadline: Instant, after_start: bool) -> Result<Wait, ScanError> {
        let mut started = !after_start;
        loop {
            if !wait_readable(self.events.as_raw_fd(), deadline)? {
                return Ok(Wait::TimedOut);
            }
            let (iter, _) = match self.events.recv::<u16, Buffer>() {
                Ok(r) => r,
                Err(SocketError::Io(e)) if e.raw_os_error() == Some(libc::ENOBUFS) => {
                    tracing::warn!(
                        "{}: scan event queue overflowed; waiting for the next event",
                        self.ifname
                    );
                    // Our start notification may be among the lost events.
                    started = true;
                    continue;
                }
                Err(e) => return Err(sock_err("receiving scan events", e)),
            };
            for m in iter {
                let m = match m {
                    Ok(m) => m,
                    Err(e) => {
                        tracing::warn!("{}: undecodable scan event skipped: {e}", self.ifname);
                        continue;
                    }
                };
                if *m.nl_type() != self.family {
                    continue;
                }
                let NlPayload::Payload(p) = m.nl_payload() else {
                    continue;
                };
                let ev = match wire::parse_event(p.as_ref()) {
                    Ok(ev) => ev,
                    Err(e) => {
                        tracing::warn!("{}: malformed scan event skipped: {e}", self.ifname);
                        continue;
                    }
                };
                if let Some(w) = scan_end(ev, self.ifindex, &mut started) {
                    return Ok(w);
                }
            }
        }
    }

    /// GET_SCAN dump of the kernel's BSS cache; retried if the cache changed mid-dump.
    fn dump(&mut self) -> Result<Vec<Bss>, ScanError> {
        for _ in 0..3 {
            let a = nla(attr::IFINDEX, self.ifindex)?;
            let (msgs, interrupted) =
                match self.request(self.family, cmd::GET_SCAN, 1, NlmF::DUMP, vec![a]) {
                    Ok(r) => r,
                    Err(ReqError::Errno(libc::ENODEV)) => {
                        return Err(ScanError::NotWireless(self.ifname.clone()));
                    }
                    Err(ReqError::Errno(e)) => {
                        return Err(ScanError::Netlink(format!(
                            "GET_SCAN {}: {}",
                            self.ifname,
                            errno_text(e)
                        )));
                    }
                    Err(ReqError::Local(e)) => return Err(e),
                };
            if interrupted {
                tracing::debug!(
                    "{}: scan dump interrupted by a cache change; retrying",
                    self.ifname
                );
                continue;
            }
            let mut out = Vec::with_capacity(msgs.len());
            let mut bad = 0usize;
            let mut first_err = None;
            for m in &msgs {
                match wire::parse_scan_message(m) {
                    Ok(Some(b)) => out.push(b),
                    Ok(None) => {}
                    Err(e) => {
                        bad += 1;
                        first_err.get_or_insert(e);
                    }
                }
            }
            if let Some(e) = first_err {
                tracing::warn!(
                    "{}: skipped {bad} of {} BSS entries the kernel reported (first problem: {e})",
                    self.ifname,
                    msgs.len()
                );
            }
            return Ok(out);
        }
        Err(ScanError::Netlink(format!(
            "GET_SCAN {}: the BSS cache kept changing during 3 dumps",
            self.ifname
        )))
    }

    fn finish(
        &mut self,
        cutoff_ns: u64,
        done_ns: u64,
        unix_ns: u64,
        provenance: Provenance,
    ) -> Result<Scan, ScanError> {
        let dump_ns = clock::boottime_ns();
        let all = self.dump()?;
        let (mut bss, dropped) = keep_fresh(all, cutoff_ns, dump_ns);
        if dropped > 0 {
            tracing::debug!(
                "{}: ignored {dropped} cached BSS entries last seen before this scan",
                self.ifname
            );
        }
        ages_relative_to(&mut bss, done_ns, dump_ns);
        Ok(Scan {
            boottime_ns: done_ns,
            unix_ns,
            provenance,
            bss,
            truth: None,
        })
    }

    fn scan_foreign(&mut self) -> Result<Scan, ScanError> {
        let deadline = Instant::now() + self.opts.timeout;
        let w = self.wait_scan_end(deadline, false)?;
        tracing::debug!("{}: foreign scan wait ended: {w:?}", self.ifname);
        let done = clock::boottime_ns();
        let unix = clock::unix_ns();
        let cutoff = self
            .foreign_cutoff_ns
            .unwrap_or_else(|| done.saturating_sub(KERNEL_CACHE_MS * 1_000_000));
        let scan = self.finish(cutoff, done, unix, Provenance::Foreign)?;
        // Next time only return what was seen after this dump.
        self.foreign_cutoff_ns = Some(done + 1);
        Ok(scan)
    }

    fn report_unprivileged(&mut self) {
        self.dump_only = true;
        tracing::warn!(
            "{}: cannot trigger scans: missing CAP_NET_ADMIN. Run as root or grant the \
             capability (systemd unit: AmbientCapabilities=CAP_NET_ADMIN; or \
             `setcap cap_net_admin+ep wifiloc`). Falling back to the results of scans other \
             programs (e.g. NetworkManager) trigger, marked provenance=foreign",
            self.ifname
        );
    }
}

fn ifindex_of(ifname: &str) -> Result<u32, ScanError> {
    if ifname.is_empty() || ifname.len() >= libc::IFNAMSIZ {
        return Err(ScanError::NoSuchInterface(ifname.to_string()));
    }
    let c = CString::new(ifname).map_err(|_| ScanError::NoSuchInterface(ifname.to_string()))?;
    // SAFETY: `c` is a valid NUL-terminated string that outlives the call.
    let idx = unsafe { libc::if_nametoindex(c.as_ptr()) };
    if idx == 0 {
        return Err(ScanError::NoSuchInterface(ifname.to_string()));
    }
    Ok(idx)
}

impl ScanSource for Nl80211Source {
    fn scan(&mut self) -> Result<Scan, ScanError> {
        if self.dump_only {
            return self.scan_foreign();
        }
        let mut attempts = 0;
        loop {
            attempts += 1;
            self.drain_events()?;
            let trigger_ns = clock::boottime_ns();
            let started = Instant::now();
            match self.trigger() {
                Ok(()) => {
                    let w = self.wait_scan_end(started + self.opts.timeout, true)?;
                    let done = clock::boottime_ns();
                    let unix = clock::unix_ns();
                    return match w {
                        Wait::Done => self.finish(trigger_ns, done, unix, Provenance::Triggered),
                        Wait::Aborted => Err(ScanError::Aborted),
                        Wait::TimedOut => {
                            // The event may have been lost (socket overrun): use what the
                            // cache holds from after our trigger, if anything.
                            let s = self.finish(trigger_ns, done, unix, Provenance::Triggered)?;
                            if s.bss.is_empty() {
                                Err(ScanError::Timeout(self.opts.timeout.as_millis() as u64))
                            } else {
                                tracing::warn!(
                                    "{}: no scan-done event within {} ms; using {} BSS seen since the trigger",
                                    self.ifname,
                                    self.opts.timeout.as_millis(),
                                    s.bss.len()
                                );
                                Ok(s)
                            }
                        }
                    };
                }
                Err(ReqError::Local(e)) => return Err(e),
                Err(ReqError::Errno(errno)) => match classify_trigger_errno(errno) {
                    TriggerFailure::Busy if attempts < 3 => {
                        tracing::info!(
                            "{}: another scan is running; using its results",
                            self.ifname
                        );
                        let w = self.wait_scan_end(started + self.opts.timeout, false)?;
                        match w {
                            Wait::Done => {
                                let done = clock::boottime_ns();
                                let unix = clock::unix_ns();
                                let cutoff =
                                    trigger_ns.saturating_sub(self.opts.timeout.as_nanos() as u64);
                                return self.finish(cutoff, done, unix, Provenance::Foreign);
                            }
                            Wait::Aborted => continue,
                            Wait::TimedOut => {
                                return Err(ScanError::Timeout(
                                    self.opts.timeout.as_millis() as u64
                                ));
                            }
                        }
                    }
                    TriggerFailure::NotPermitted => {
                        self.report_unprivileged();
                        return self.scan_foreign();
                    }
                    TriggerFailure::FlagsUnsupported if self.opts.flush && self.flags_supported => {
                        tracing::info!(
                            "{}: scan flags refused ({}); scanning without FLUSH",
                            self.ifname,
                            errno_text(errno)
                        );
                        self.flags_supported = false;
                        continue;
                    }
                    TriggerFailure::Down => {
                        return Err(ScanError::InterfaceDown(self.ifname.clone()));
                    }
                    TriggerFailure::NoDevice => {
                        return Err(match ifindex_of(&self.ifname) {
                            Ok(_) => ScanError::NotWireless(self.ifname.clone()),
                            Err(e) => e,
                        });
                    }
                    _ => {
                        return Err(ScanError::Netlink(format!(
                            "TRIGGER_SCAN on {} failed: {}",
                            self.ifname,
                            errno_text(errno)
                        )));
                    }
                },
            }
        }
    }

    fn set_frequencies(&mut self, mhz: &[u32]) -> bool {
        mhz.clone_into(&mut self.opts.frequencies_mhz);
        true
    }

    fn describe(&self) -> String {
        if self.dump_only {
            format!("nl80211 {} (dump-only: no CAP_NET_ADMIN)", self.ifname)
        } else {
            format!("nl80211 {}", self.ifname)
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use osmag::MacAddr;

    fn b(age_ms: u32, boot: Option<u64>) -> Bss {
        Bss {
            bssid: MacAddr([2, 0, 0, 0, 0, 1]),
            frequency_mhz: 2412,
            signal_dbm: -40.0,
            age_ms,
            last_seen_boottime_ns: boot,
            ssid: None,
        }
    }

    #[test]
    fn errno_classes() {
        assert_eq!(classify_trigger_errno(libc::EBUSY), TriggerFailure::Busy);
        assert_eq!(
            classify_trigger_errno(libc::EPERM),
            TriggerFailure::NotPermitted
        );
        assert_eq!(
            classify_trigger_errno(libc::EOPNOTSUPP),
            TriggerFailure::FlagsUnsupported
        );
        assert_eq!(classify_trigger_errno(libc::ENETDOWN), TriggerFailure::Down);
        assert_eq!(
            classify_trigger_errno(libc::ENODEV),
            TriggerFailure::NoDevice
        );
        assert_eq!(classify_trigger_errno(libc::ENOMEM), TriggerFailure::Other);
    }

    #[test]
    fn only_our_scan_ends_the_wait() {
        let ev = |cmd, ifindex| wire::ScanEvent {
            cmd,
            ifindex: Some(ifindex),
        };
        // A previous scan's end queued before our trigger's start notification is ignored.
        let mut started = false;
        assert_eq!(
            scan_end(ev(cmd::NEW_SCAN_RESULTS, 5), 5, &mut started),
            None
        );
        assert_eq!(scan_end(ev(cmd::TRIGGER_SCAN, 6), 5, &mut started), None);
        assert!(!started, "another interface's start does not count");
        assert_eq!(scan_end(ev(cmd::TRIGGER_SCAN, 5), 5, &mut started), None);
        assert!(started);
        assert_eq!(
            scan_end(ev(cmd::NEW_SCAN_RESULTS, 6), 5, &mut started),
            None
        );
        assert_eq!(
            scan_end(ev(cmd::NEW_SCAN_RESULTS, 5), 5, &mut started),
            Some(Wait::Done)
        );
        // Waiting for someone else's scan: any end counts.
        let mut started = true;
        assert_eq!(
            scan_end(ev(cmd::SCAN_ABORTED, 5), 5, &mut started),
            Some(Wait::Aborted)
        );
        let no_if = wire::ScanEvent {
            cmd: cmd::NEW_SCAN_RESULTS,
            ifindex: None,
        };
        assert_eq!(scan_end(no_if, 5, &mut started), None);
    }

    #[test]
    fn stale_entries_are_dropped() {
        let s = 1_000_000_000u64;
        let trigger = 10 * s;
        let dump = 13 * s;
        let list = vec![
            b(0, Some(trigger + 1)), // seen after trigger
            b(0, Some(trigger - 1)), // cached before trigger
            b(2_000, None),          // seen 11 s: after
            b(4_000, None),          // seen 9 s: before
            b(3_010, None),          // 9.99 s: within jiffy slack
        ];
        let (kept, dropped) = keep_fresh(list, trigger, dump);
        assert_eq!(dropped, 2);
        assert_eq!(kept.len(), 3);
        assert_eq!(kept[0].last_seen_boottime_ns, Some(trigger + 1));
        assert_eq!(kept[1].age_ms, 2_000);
        assert_eq!(kept[2].age_ms, 3_010);
    }

    #[test]
    fn ages_are_relative_to_completion() {
        let s = 1_000_000_000u64;
        let mut v = vec![b(999, Some(9 * s)), b(500, None), b(100, None)];
        ages_relative_to(&mut v, 10 * s, 10 * s + 200_000_000);
        assert_eq!(v[0].age_ms, 1000);
        assert_eq!(v[1].age_ms, 300);
        assert_eq!(v[2].age_ms, 0);
    }

    #[test]
    fn bad_interface_names() {
        for n in ["", "this-name-is-far-too-long", "a\0b", "wifiloc-nonexist"] {
            assert!(
                matches!(ifindex_of(n), Err(ScanError::NoSuchInterface(_))),
                "{n:?}"
            );
        }
        assert!(ifindex_of("lo").is_ok());
    }

    /// On a kernel without cfg80211 (this build machine, CI) opening fails with NoNl80211;
    /// with cfg80211, a non-wireless interface is refused as NotWireless.
    #[test]
    fn open_on_this_kernel_fails_clearly() {
        let has_cfg80211 = std::path::Path::new("/sys/module/cfg80211").exists();
        match Nl80211Source::open("lo", ScanOptions::default()) {
            Err(ScanError::NoNl80211) => assert!(!has_cfg80211, "cfg80211 is loaded"),
            Err(ScanError::NotWireless(n)) => {
                assert!(has_cfg80211);
                assert_eq!(n, "lo");
            }
            Err(ScanError::Netlink(m)) => {
                println!("skipping: generic netlink unusable in this sandbox: {m}");
            }
            other => panic!("unexpected: {other:?}"),
        }
    }
}
