//! Pure parsing (and fixture encoding) of nl80211 netlink attributes: the only code that reads
//! kernel bytes, kept free of sockets so it can be unit-tested, property-tested and fuzzed.
//!
//! Layouts follow `include/uapi/linux/netlink.h` (struct nlattr: u16 length including the
//! 4-byte header, u16 type whose top two bits are NLA_F_NESTED / NLA_F_NET_BYTEORDER,
//! payload padded to 4 bytes) and `include/uapi/linux/nl80211.h` (enum nl80211_bss), with
//! integers in host byte order. Attribute numbers come from `linux-raw-sys`.

use linux_raw_sys::netlink::{nl80211_attrs, nl80211_bss, nl80211_commands};
use osmag::MacAddr;

use crate::Bss;

/// nl80211 command numbers the scanner sends or listens for (from `linux-raw-sys`).
pub mod cmd {
    use super::nl80211_commands as c;
    /// Query one interface (used to tell "not wireless" from other failures).
    pub const GET_INTERFACE: u8 = c::NL80211_CMD_GET_INTERFACE as u8;
    /// Dump the kernel's BSS cache.
    pub const GET_SCAN: u8 = c::NL80211_CMD_GET_SCAN as u8;
    /// Start a scan (and, as a multicast event, "a scan started").
    pub const TRIGGER_SCAN: u8 = c::NL80211_CMD_TRIGGER_SCAN as u8;
    /// Multicast event: a scan finished and its results are in the cache.
    pub const NEW_SCAN_RESULTS: u8 = c::NL80211_CMD_NEW_SCAN_RESULTS as u8;
    /// Multicast event: a scan was aborted.
    pub const SCAN_ABORTED: u8 = c::NL80211_CMD_SCAN_ABORTED as u8;
}

/// Top-level nl80211 attribute numbers the scanner uses (from `linux-raw-sys`).
pub mod attr {
    use super::nl80211_attrs as a;
    /// u32 interface index.
    pub const IFINDEX: u16 = a::NL80211_ATTR_IFINDEX as u16;
    /// Nested list of u32 frequencies (MHz) to scan.
    pub const SCAN_FREQUENCIES: u16 = a::NL80211_ATTR_SCAN_FREQUENCIES as u16;
    /// Nested list of SSIDs to probe for; one empty SSID = wildcard (active scan).
    pub const SCAN_SSIDS: u16 = a::NL80211_ATTR_SCAN_SSIDS as u16;
    /// Nested BSS description in a GET_SCAN reply.
    pub const BSS: u16 = a::NL80211_ATTR_BSS as u16;
    /// u32 bit set of `NL80211_SCAN_FLAG_*`.
    pub const SCAN_FLAGS: u16 = a::NL80211_ATTR_SCAN_FLAGS as u16;
}

/// Attribute numbers inside NL80211_ATTR_BSS (`enum nl80211_bss`, from `linux-raw-sys`).
pub mod bss {
    use super::nl80211_bss as b;
    /// 6-byte BSSID.
    pub const BSSID: u16 = b::NL80211_BSS_BSSID as u16;
    /// u32 channel centre frequency, MHz.
    pub const FREQUENCY: u16 = b::NL80211_BSS_FREQUENCY as u16;
    /// u64 TSF (only used by fixtures, to look like the kernel's output).
    pub const TSF: u16 = b::NL80211_BSS_TSF as u16;
    /// IEs of the last frame received (probe response or beacon).
    pub const INFORMATION_ELEMENTS: u16 = b::NL80211_BSS_INFORMATION_ELEMENTS as u16;
    /// s32 signal, mBm (dBm × 100).
    pub const SIGNAL_MBM: u16 = b::NL80211_BSS_SIGNAL_MBM as u16;
    /// u8 signal in unspecified units 0..100 (drivers without dBm).
    pub const SIGNAL_UNSPEC: u16 = b::NL80211_BSS_SIGNAL_UNSPEC as u16;
    /// u32 ms since the BSS was last seen.
    pub const SEEN_MS_AGO: u16 = b::NL80211_BSS_SEEN_MS_AGO as u16;
    /// IEs of the last beacon (fallback when INFORMATION_ELEMENTS is absent).
    pub const BEACON_IES: u16 = b::NL80211_BSS_BEACON_IES as u16;
    /// u64 CLOCK_BOOTTIME ns when last seen.
    pub const LAST_SEEN_BOOTTIME: u16 = b::NL80211_BSS_LAST_SEEN_BOOTTIME as u16;
    /// Alignment padding before 64-bit attributes (ignored).
    pub const PAD: u16 = b::NL80211_BSS_PAD as u16;
}

/// `NL80211_SCAN_FLAG_FLUSH`: drop cached BSS entries not seen by this scan.
pub const SCAN_FLAG_FLUSH: u32 =
    linux_raw_sys::netlink::nl80211_scan_flags::NL80211_SCAN_FLAG_FLUSH as u32;

/// Size of struct nlattr.
pub const NLA_HDRLEN: usize = 4;
/// Size of struct genlmsghdr (cmd, version, reserved).
pub const GENL_HDRLEN: usize = 4;
/// Mask removing NLA_F_NESTED and NLA_F_NET_BYTEORDER from an attribute type.
pub const NLA_TYPE_MASK: u16 = 0x3fff;
/// Information element id of the SSID (IEEE 802.11-2020 9.4.2.2).
pub const IE_SSID: u8 = 0;
/// Longest valid SSID, bytes.
pub const SSID_MAX_LEN: usize = 32;

/// Why kernel bytes could not be understood; names the attribute and what was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// An attribute header or payload runs past the end of its container.
    #[error(
        "{container}: attribute at byte {offset} is truncated: needs {need} bytes, {have} left"
    )]
    Truncated {
        /// Which attribute list ("BSS", "genl message", ...).
        container: &'static str,
        /// Byte offset of the attribute in the list.
        offset: usize,
        /// Bytes the attribute claims.
        need: usize,
        /// Bytes actually left.
        have: usize,
    },
    /// An attribute length field smaller than its own header.
    #[error("{container}: attribute at byte {offset} has invalid length {len} (minimum 4)")]
    BadAttrLen {
        /// Which attribute list.
        container: &'static str,
        /// Byte offset of the attribute in the list.
        offset: usize,
        /// The length field.
        len: usize,
    },
    /// An attribute with the wrong payload size for its type.
    #[error("{name}: payload is {len} bytes, expected {expected}")]
    BadPayload {
        /// nl80211 attribute name.
        name: &'static str,
        /// Payload length found.
        len: usize,
        /// What nl80211.h specifies.
        expected: &'static str,
    },
    /// A required attribute is absent.
    #[error("missing {0}")]
    Missing(&'static str),
    /// The generic netlink header is shorter than 4 bytes.
    #[error("generic netlink message of {0} bytes is shorter than its 4-byte header")]
    ShortGenl(usize),
}

/// One netlink attribute: its type (flags masked off) and payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attr<'a> {
    /// Attribute type without NLA_F_NESTED / NLA_F_NET_BYTEORDER.
    pub kind: u16,
    /// Payload bytes (padding excluded).
    pub payload: &'a [u8],
}

/// Iterates over a netlink attribute list, yielding an error (then stopping) at the first
/// malformed attribute instead of guessing.
#[derive(Debug, Clone)]
pub struct Attrs<'a> {
    buf: &'a [u8],
    pos: usize,
    container: &'static str,
    failed: bool,
}

impl<'a> Attrs<'a> {
    /// Starts iterating `buf`; `container` names the list in error messages.
    pub fn new(buf: &'a [u8], container: &'static str) -> Attrs<'a> {
        Attrs {
            buf,
            pos: 0,
            container,
            failed: false,
        }
    }
}

impl<'a> Iterator for Attrs<'a> {
    type Item = Result<Attr<'a>, ParseError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.pos >= self.buf.len() {
            return None;
        }
        let rest = &self.buf[self.pos..];
        let offset = self.pos;
        if rest.len() < NLA_HDRLEN {
            self.failed = true;
            return Some(Err(ParseError::Truncated {
                container: self.container,
                offset,
                need: NLA_HDRLEN,
                have: rest.len(),
            }));
        }
        let len = usize::from(u16::from_ne_bytes([rest[0], rest[1]]));
        let kind = u16::from_ne_bytes([rest[2], rest[3]]) & NLA_TYPE_MASK;
        if len < NLA_HDRLEN {
            self.failed = true;
            return Some(Err(ParseError::BadAttrLen {
                container: self.container,
                offset,
                len,
            }));
        }
        if len > rest.len() {
            self.failed = true;
            return Some(Err(ParseError::Truncated {
                container: self.container,
                offset,
                need: len,
                have: rest.len(),
            }));
        }
        let payload = &rest[NLA_HDRLEN..len];
        // The last attribute may omit its trailing padding.
        self.pos += align4(len).min(rest.len());
        Some(Ok(Attr { kind, payload }))
    }
}

/// Rounds up to the 4-byte netlink alignment.
pub fn align4(n: usize) -> usize {
    (n + 3) & !3
}

fn u32_of(name: &'static str, p: &[u8]) -> Result<u32, ParseError> {
    let b: [u8; 4] = p.try_into().map_err(|_| ParseError::BadPayload {
        name,
        len: p.len(),
        expected: "4 bytes (u32)",
    })?;
    Ok(u32::from_ne_bytes(b))
}

fn u64_of(name: &'static str, p: &[u8]) -> Result<u64, ParseError> {
    let b: [u8; 8] = p.try_into().map_err(|_| ParseError::BadPayload {
        name,
        len: p.len(),
        expected: "8 bytes (u64)",
    })?;
    Ok(u64::from_ne_bytes(b))
}

/// Converts SIGNAL_UNSPEC (0..100) to dBm with the inverse of NetworkManager's
/// quality = 2 × (dBm + 100) mapping, so such drivers still rank APs sensibly.
pub fn unspec_to_dbm(q: u8) -> f64 {
    f64::from(q.min(100)) / 2.0 - 100.0
}

/// Parses the payload of one NL80211_ATTR_BSS (its nested attributes) into a [`Bss`].
///
/// Required: BSSID, FREQUENCY, SEEN_MS_AGO and SIGNAL_MBM (or SIGNAL_UNSPEC, mapped with
/// [`unspec_to_dbm`]). The SSID comes from INFORMATION_ELEMENTS, else BEACON_IES; it is
/// informative only (localization keys on the BSSID), so a malformed IE list yields
/// `ssid: None` rather than losing the reading. `age_ms` is the kernel's SEEN_MS_AGO.
pub fn parse_bss(buf: &[u8]) -> Result<Bss, ParseError> {
    let mut bssid = None;
    let mut freq = None;
    let mut mbm = None;
    let mut unspec = None;
    let mut seen = None;
    let mut boottime = None;
    let mut ies = None;
    let mut beacon_ies = None;
    for a in Attrs::new(buf, "NL80211_ATTR_BSS") {
        let a = a?;
        match a.kind {
            bss::BSSID => {
                let b: [u8; 6] = a.payload.try_into().map_err(|_| ParseError::BadPayload {
                    name: "NL80211_BSS_BSSID",
                    len: a.payload.len(),
                    expected: "6 bytes (MAC address)",
                })?;
                bssid = Some(MacAddr(b));
            }
            bss::FREQUENCY => freq = Some(u32_of("NL80211_BSS_FREQUENCY", a.payload)?),
            bss::SIGNAL_MBM => {
                mbm = Some(u32_of("NL80211_BSS_SIGNAL_MBM", a.payload)? as i32);
            }
            bss::SIGNAL_UNSPEC => {
                let [q] = a.payload else {
                    return Err(ParseError::BadPayload {
                        name: "NL80211_BSS_SIGNAL_UNSPEC",
                        len: a.payload.len(),
                        expected: "1 byte (u8)",
                    });
                };
                unspec = Some(*q);
            }
            bss::SEEN_MS_AGO => seen = Some(u32_of("NL80211_BSS_SEEN_MS_AGO", a.payload)?),
            bss::LAST_SEEN_BOOTTIME => {
                boottime = Some(u64_of("NL80211_BSS_LAST_SEEN_BOOTTIME", a.payload)?);
            }
            bss::INFORMATION_ELEMENTS => ies = Some(a.payload),
            bss::BEACON_IES => beacon_ies = Some(a.payload),
            _ => {}
        }
    }
    let bssid = bssid.ok_or(ParseError::Missing("NL80211_BSS_BSSID"))?;
    let frequency_mhz = freq.ok_or(ParseError::Missing("NL80211_BSS_FREQUENCY"))?;
    let signal_dbm = match (mbm, unspec) {
        (Some(m), _) => f64::from(m) / 100.0,
        (None, Some(q)) => unspec_to_dbm(q),
        (None, None) => {
            return Err(ParseError::Missing(
                "NL80211_BSS_SIGNAL_MBM or NL80211_BSS_SIGNAL_UNSPEC",
            ));
        }
    };
    let age_ms = seen.ok_or(ParseError::Missing("NL80211_BSS_SEEN_MS_AGO"))?;
    let ssid = ies
        .and_then(ssid_from_ies)
        .or_else(|| beacon_ies.and_then(ssid_from_ies));
    Ok(Bss {
        bssid,
        frequency_mhz,
        signal_dbm,
        age_ms,
        last_seen_boottime_ns: boottime,
        ssid,
    })
}

/// Finds the SSID element in an 802.11 information-element list (id, len, data…).
///
/// Returns None when the SSID is absent, hidden (empty or all zero bytes), longer than 32
/// bytes, or the list is malformed before it. Non-UTF-8 SSIDs are kept, escaped as `\xNN`.
pub fn ssid_from_ies(mut ies: &[u8]) -> Option<String> {
    while let [id, len, rest @ ..] = ies {
        let len = usize::from(*len);
        if rest.len() < len {
            return None;
        }
        let (data, tail) = rest.split_at(len);
        if *id == IE_SSID {
            if data.is_empty() || data.len() > SSID_MAX_LEN || data.iter().all(|&b| b == 0) {
                return None;
            }
            return Some(match std::str::from_utf8(data) {
                Ok(s) => s.to_string(),
                Err(_) => data.escape_ascii().to_string(),
            });
        }
        ies = tail;
    }
    None
}

/// Splits a generic netlink payload into its command and attribute bytes.
pub fn genl_split(payload: &[u8]) -> Result<(u8, &[u8]), ParseError> {
    if payload.len() < GENL_HDRLEN {
        return Err(ParseError::ShortGenl(payload.len()));
    }
    Ok((payload[0], &payload[GENL_HDRLEN..]))
}

/// Parses one GET_SCAN dump message (generic netlink payload): `Ok(None)` when it carries no
/// NL80211_ATTR_BSS, else the parsed BSS.
pub fn parse_scan_message(payload: &[u8]) -> Result<Option<Bss>, ParseError> {
    let (_cmd, attrs) = genl_split(payload)?;
    for a in Attrs::new(attrs, "GET_SCAN message") {
        let a = a?;
        if a.kind == attr::BSS {
            return parse_bss(a.payload).map(Some);
        }
    }
    Ok(None)
}

/// A scan-group multicast event: the nl80211 command and the interface it concerns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanEvent {
    /// nl80211 command (see [`cmd`]).
    pub cmd: u8,
    /// NL80211_ATTR_IFINDEX, when present.
    pub ifindex: Option<u32>,
}

/// Parses a scan multicast event (generic netlink payload).
pub fn parse_event(payload: &[u8]) -> Result<ScanEvent, ParseError> {
    let (cmd, attrs) = genl_split(payload)?;
    let mut ifindex = None;
    for a in Attrs::new(attrs, "scan event") {
        let a = a?;
        if a.kind == attr::IFINDEX {
            ifindex = Some(u32_of("NL80211_ATTR_IFINDEX", a.payload)?);
        }
    }
    Ok(ScanEvent { cmd, ifindex })
}

/// What the generic netlink controller says about a family: its id and multicast groups.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FamilyInfo {
    /// The family id (netlink message type for its requests).
    pub id: u16,
    /// (name, id) of each multicast group.
    pub groups: Vec<(String, u32)>,
}

/// CTRL_ATTR_FAMILY_ID.
const CTRL_ATTR_FAMILY_ID: u16 = 1;
/// CTRL_ATTR_MCAST_GROUPS.
const CTRL_ATTR_MCAST_GROUPS: u16 = 7;
/// CTRL_ATTR_MCAST_GRP_NAME.
const CTRL_ATTR_MCAST_GRP_NAME: u16 = 1;
/// CTRL_ATTR_MCAST_GRP_ID.
const CTRL_ATTR_MCAST_GRP_ID: u16 = 2;

/// Parses a CTRL_CMD_NEWFAMILY reply (generic netlink payload).
pub fn parse_family(payload: &[u8]) -> Result<FamilyInfo, ParseError> {
    let (_cmd, attrs) = genl_split(payload)?;
    let mut id = None;
    let mut groups = Vec::new();
    for a in Attrs::new(attrs, "CTRL_CMD_NEWFAMILY") {
        let a = a?;
        match a.kind {
            CTRL_ATTR_FAMILY_ID => {
                let b: [u8; 2] = a.payload.try_into().map_err(|_| ParseError::BadPayload {
                    name: "CTRL_ATTR_FAMILY_ID",
                    len: a.payload.len(),
                    expected: "2 bytes (u16)",
                })?;
                id = Some(u16::from_ne_bytes(b));
            }
            CTRL_ATTR_MCAST_GROUPS => {
                for g in Attrs::new(a.payload, "CTRL_ATTR_MCAST_GROUPS") {
                    let mut name = None;
                    let mut gid = None;
                    for ga in Attrs::new(g?.payload, "CTRL_ATTR_MCAST_GROUPS entry") {
                        let ga = ga?;
                        match ga.kind {
                            CTRL_ATTR_MCAST_GRP_NAME => {
                                let raw = ga.payload.split(|&b| b == 0).next().unwrap_or(&[]);
                                name = Some(String::from_utf8_lossy(raw).into_owned());
                            }
                            CTRL_ATTR_MCAST_GRP_ID => {
                                gid = Some(u32_of("CTRL_ATTR_MCAST_GRP_ID", ga.payload)?);
                            }
                            _ => {}
                        }
                    }
                    if let (Some(n), Some(i)) = (name, gid) {
                        groups.push((n, i));
                    }
                }
            }
            _ => {}
        }
    }
    Ok(FamilyInfo {
        id: id.ok_or(ParseError::Missing("CTRL_ATTR_FAMILY_ID"))?,
        groups,
    })
}

/// Appends one attribute (header, payload, padding) to `out`: the fixture builder, and the
/// exact inverse of [`Attrs`].
///
/// # Panics
/// Never for payloads up to 65531 bytes; longer payloads are truncated in the length field,
/// which only fixture code could ask for.
pub fn put_attr(out: &mut Vec<u8>, kind: u16, payload: &[u8]) {
    let len = u16::try_from(NLA_HDRLEN + payload.len()).unwrap_or(u16::MAX);
    out.extend_from_slice(&len.to_ne_bytes());
    out.extend_from_slice(&kind.to_ne_bytes());
    out.extend_from_slice(payload);
    while !out.len().is_multiple_of(4) {
        out.push(0);
    }
}

/// Encodes a [`Bss`] the way the kernel's nl80211_send_bss does (BSSID, FREQUENCY, TSF,
/// INFORMATION_ELEMENTS with an SSID element, SIGNAL_MBM, SEEN_MS_AGO, PAD +
/// LAST_SEEN_BOOTTIME), for fixtures and the parse roundtrip property.
pub fn encode_bss(b: &Bss) -> Vec<u8> {
    let mut out = Vec::new();
    put_attr(&mut out, bss::BSSID, &b.bssid.0);
    put_attr(&mut out, bss::FREQUENCY, &b.frequency_mhz.to_ne_bytes());
    put_attr(&mut out, bss::TSF, &0x1234_5678_u64.to_ne_bytes());
    let mut ies = Vec::new();
    if let Some(s) = &b.ssid {
        let bytes = s.as_bytes();
        let n = bytes.len().min(SSID_MAX_LEN);
        ies.push(IE_SSID);
        ies.push(n as u8);
        ies.extend_from_slice(&bytes[..n]);
    }
    // Supported rates element, present in every real beacon.
    ies.extend_from_slice(&[1, 4, 0x82, 0x84, 0x8b, 0x96]);
    put_attr(&mut out, bss::INFORMATION_ELEMENTS, &ies);
    let mbm = (b.signal_dbm * 100.0).round() as i32;
    put_attr(&mut out, bss::SIGNAL_MBM, &mbm.to_ne_bytes());
    put_attr(&mut out, bss::SEEN_MS_AGO, &b.age_ms.to_ne_bytes());
    if let Some(t) = b.last_seen_boottime_ns {
        put_attr(&mut out, bss::PAD, &[]);
        put_attr(&mut out, bss::LAST_SEEN_BOOTTIME, &t.to_ne_bytes());
    }
    out
}

/// Wraps an encoded BSS into a GET_SCAN reply payload (genl header + IFINDEX + nested BSS).
pub fn encode_scan_message(ifindex: u32, bss_attrs: &[u8]) -> Vec<u8> {
    let mut out = vec![cmd::NEW_SCAN_RESULTS, 1, 0, 0];
    put_attr(&mut out, attr::IFINDEX, &ifindex.to_ne_bytes());
    put_attr(&mut out, attr::BSS | 0x8000, bss_attrs);
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn mac(s: &str) -> MacAddr {
        s.parse().unwrap_or_default()
    }

    /// A byte-exact BSS attribute list as a 6.1 kernel sends it for an hwsim AP, written out
    /// by hand from nl80211.h (little-endian host).
    fn kernel_fixture() -> Vec<u8> {
        let mut v: Vec<u8> = Vec::new();
        // BSSID: len 10, type 1, 02:00:00:00:00:00, 2 bytes padding
        v.extend_from_slice(&[10, 0, 1, 0, 0x02, 0, 0, 0, 0, 0, 0, 0]);
        // FREQUENCY: len 8, type 2, 2412
        v.extend_from_slice(&[8, 0, 2, 0, 0x6c, 0x09, 0, 0]);
        // INFORMATION_ELEMENTS: len 4+15, type 6: SSID "hwsim-ap0" (id 0, len 9) + rates (1,4,..)
        v.extend_from_slice(&[19, 0, 6, 0]);
        v.extend_from_slice(&[0, 9]);
        v.extend_from_slice(b"hwsim-ap0");
        v.extend_from_slice(&[1, 2, 0x82, 0x84]);
        v.push(0); // pad 19 -> 20
        // SIGNAL_MBM: len 8, type 7, -4500 mBm
        v.extend_from_slice(&[8, 0, 7, 0]);
        v.extend_from_slice(&(-4500i32).to_le_bytes());
        // SEEN_MS_AGO: len 8, type 10, 120 ms
        v.extend_from_slice(&[8, 0, 10, 0, 120, 0, 0, 0]);
        // PAD: len 4, type 16; LAST_SEEN_BOOTTIME: len 12, type 15
        v.extend_from_slice(&[4, 0, 16, 0]);
        v.extend_from_slice(&[12, 0, 15, 0]);
        v.extend_from_slice(&5_000_000_000u64.to_le_bytes());
        v
    }

    #[test]
    #[cfg(target_endian = "little")]
    fn parses_kernel_layout_byte_exact() {
        let b = parse_bss(&kernel_fixture()).unwrap();
        assert_eq!(b.bssid, mac("02:00:00:00:00:00"));
        assert_eq!(b.frequency_mhz, 2412);
        assert_eq!(b.signal_dbm, -45.0);
        assert_eq!(b.age_ms, 120);
        assert_eq!(b.last_seen_boottime_ns, Some(5_000_000_000));
        assert_eq!(b.ssid.as_deref(), Some("hwsim-ap0"));
    }

    #[test]
    #[cfg(target_endian = "little")]
    fn nested_in_scan_message() {
        let msg = encode_scan_message(7, &kernel_fixture());
        let b = parse_scan_message(&msg).unwrap().unwrap();
        assert_eq!(b.frequency_mhz, 2412);
        // A message without NL80211_ATTR_BSS is not an error, just empty.
        let mut empty = vec![cmd::NEW_SCAN_RESULTS, 1, 0, 0];
        put_attr(&mut empty, attr::IFINDEX, &7u32.to_ne_bytes());
        assert_eq!(parse_scan_message(&empty).unwrap(), None);
        assert_eq!(parse_scan_message(&[1, 2]), Err(ParseError::ShortGenl(2)));
    }

    #[test]
    fn event_ifindex() {
        let mut m = vec![cmd::NEW_SCAN_RESULTS, 1, 0, 0];
        put_attr(&mut m, 1, &0u32.to_ne_bytes()); // WIPHY
        put_attr(&mut m, attr::IFINDEX, &42u32.to_ne_bytes());
        let e = parse_event(&m).unwrap();
        assert_eq!(e.cmd, cmd::NEW_SCAN_RESULTS);
        assert_eq!(e.ifindex, Some(42));
    }

    #[test]
    fn family_reply() {
        let mut m = vec![1, 2, 0, 0];
        put_attr(&mut m, 2, b"nl80211\0");
        put_attr(&mut m, CTRL_ATTR_FAMILY_ID, &0x1cu16.to_ne_bytes());
        let mut groups = Vec::new();
        for (i, (n, id)) in [("config", 4u32), ("scan", 5), ("mlme", 7)]
            .iter()
            .enumerate()
        {
            let mut g = Vec::new();
            put_attr(&mut g, CTRL_ATTR_MCAST_GRP_ID, &id.to_ne_bytes());
            put_attr(
                &mut g,
                CTRL_ATTR_MCAST_GRP_NAME,
                format!("{n}\0").as_bytes(),
            );
            put_attr(&mut groups, (i + 1) as u16 | 0x8000, &g);
        }
        put_attr(&mut m, CTRL_ATTR_MCAST_GROUPS | 0x8000, &groups);
        let f = parse_family(&m).unwrap();
        assert_eq!(f.id, 0x1c);
        assert_eq!(f.groups[1], ("scan".to_string(), 5));
        assert_eq!(f.groups.len(), 3);
        let mut no_id = vec![1, 2, 0, 0];
        put_attr(&mut no_id, 2, b"nl80211\0");
        assert_eq!(
            parse_family(&no_id),
            Err(ParseError::Missing("CTRL_ATTR_FAMILY_ID"))
        );
    }

    fn base() -> Bss {
        Bss {
            bssid: mac("9c:b2:e8:92:b4:d4"),
            frequency_mhz: 5180,
            signal_dbm: -61.5,
            age_ms: 7,
            last_seen_boottime_ns: None,
            ssid: Some("ShanghaiTech".into()),
        }
    }

    #[test]
    fn roundtrip_with_and_without_ssid() {
        let b = base();
        assert_eq!(parse_bss(&encode_bss(&b)).unwrap(), b);
        let hidden = Bss {
            ssid: None,
            ..base()
        };
        assert_eq!(parse_bss(&encode_bss(&hidden)).unwrap(), hidden);
    }

    #[test]
    fn ssid_edge_cases() {
        assert_eq!(ssid_from_ies(&[]), None);
        assert_eq!(ssid_from_ies(&[0, 0]), None, "empty SSID = hidden");
        assert_eq!(
            ssid_from_ies(&[0, 3, 0, 0, 0]),
            None,
            "zeroed SSID = hidden"
        );
        assert_eq!(
            ssid_from_ies(&[1, 1, 0x82, 0, 2, b'h', b'i']).as_deref(),
            Some("hi")
        );
        assert_eq!(ssid_from_ies(&[0, 5, b'a']), None, "truncated element");
        assert_eq!(ssid_from_ies(&[1, 9, 0]), None, "malformed before the SSID");
        assert_eq!(
            ssid_from_ies(&[0, 2, 0xff, b'a']).as_deref(),
            Some("\\xffa")
        );
        let mut long = vec![0, 33];
        long.extend_from_slice(&[b'x'; 33]);
        assert_eq!(ssid_from_ies(&long), None, "SSIDs are at most 32 bytes");
    }

    #[test]
    fn beacon_ies_fallback_and_malformed_ies_keep_reading() {
        let mut v = Vec::new();
        put_attr(&mut v, bss::BSSID, &[1, 2, 3, 4, 5, 6]);
        put_attr(&mut v, bss::FREQUENCY, &2437u32.to_ne_bytes());
        put_attr(&mut v, bss::SIGNAL_MBM, &(-7000i32).to_ne_bytes());
        put_attr(&mut v, bss::SEEN_MS_AGO, &0u32.to_ne_bytes());
        put_attr(&mut v, bss::INFORMATION_ELEMENTS, &[0, 40, 1]); // malformed
        put_attr(&mut v, bss::BEACON_IES, &[0, 4, b'b', b'e', b'a', b'c']);
        let b = parse_bss(&v).unwrap();
        assert_eq!(b.ssid.as_deref(), Some("beac"));
        assert_eq!(b.signal_dbm, -70.0);
    }

    #[test]
    fn signal_unspec_fallback() {
        let mut v = Vec::new();
        put_attr(&mut v, bss::BSSID, &[1, 2, 3, 4, 5, 6]);
        put_attr(&mut v, bss::FREQUENCY, &2437u32.to_ne_bytes());
        put_attr(&mut v, bss::SIGNAL_UNSPEC, &[60]);
        put_attr(&mut v, bss::SEEN_MS_AGO, &0u32.to_ne_bytes());
        assert_eq!(parse_bss(&v).unwrap().signal_dbm, -70.0);
        assert_eq!(unspec_to_dbm(100), -50.0);
        assert_eq!(unspec_to_dbm(255), -50.0);
    }

    #[test]
    fn missing_and_malformed_attributes() {
        let full = encode_bss(&base());
        // Drop each required attribute in turn.
        for (kind, name) in [
            (bss::BSSID, "NL80211_BSS_BSSID"),
            (bss::FREQUENCY, "NL80211_BSS_FREQUENCY"),
            (
                bss::SIGNAL_MBM,
                "NL80211_BSS_SIGNAL_MBM or NL80211_BSS_SIGNAL_UNSPEC",
            ),
            (bss::SEEN_MS_AGO, "NL80211_BSS_SEEN_MS_AGO"),
        ] {
            let mut v = Vec::new();
            for a in Attrs::new(&full, "t") {
                let a = a.unwrap();
                if a.kind != kind {
                    put_attr(&mut v, a.kind, a.payload);
                }
            }
            assert_eq!(parse_bss(&v), Err(ParseError::Missing(name)));
        }
        // Wrong payload sizes.
        let mut v = Vec::new();
        put_attr(&mut v, bss::BSSID, &[1, 2, 3]);
        assert!(matches!(
            parse_bss(&v),
            Err(ParseError::BadPayload {
                name: "NL80211_BSS_BSSID",
                len: 3,
                ..
            })
        ));
        let mut v = Vec::new();
        put_attr(&mut v, bss::FREQUENCY, &[1, 2]);
        assert!(matches!(
            parse_bss(&v),
            Err(ParseError::BadPayload { len: 2, .. })
        ));
        let mut v = Vec::new();
        put_attr(&mut v, bss::LAST_SEEN_BOOTTIME, &[0; 4]);
        assert!(matches!(
            parse_bss(&v),
            Err(ParseError::BadPayload { len: 4, .. })
        ));
        let mut v = Vec::new();
        put_attr(&mut v, bss::SIGNAL_UNSPEC, &[1, 2]);
        assert!(matches!(
            parse_bss(&v),
            Err(ParseError::BadPayload { len: 2, .. })
        ));
    }

    #[test]
    fn truncated_messages() {
        let full = encode_bss(&base());
        // Every strict prefix that cuts an attribute must fail, never panic or succeed silently
        // with a partial attribute.
        let mut boundaries = vec![0usize];
        let mut pos = 0;
        for a in Attrs::new(&full, "t") {
            pos += align4(NLA_HDRLEN + a.unwrap().payload.len());
            boundaries.push(pos.min(full.len()));
        }
        for cut in 0..full.len() {
            let r = parse_bss(&full[..cut]);
            if boundaries.contains(&cut) {
                // Cut between attributes: a required attribute is missing.
                assert!(matches!(r, Err(ParseError::Missing(_))), "cut {cut}: {r:?}");
            } else {
                assert!(
                    matches!(
                        r,
                        Err(ParseError::Truncated { .. }) | Err(ParseError::Missing(_))
                    ),
                    "cut {cut}: {r:?}"
                );
            }
        }
        // A length field below the header size.
        let bad = [2u8, 0, 1, 0, 0, 0];
        assert!(matches!(
            parse_bss(&bad),
            Err(ParseError::BadAttrLen {
                len: 2,
                offset: 0,
                ..
            })
        ));
        // A length field past the end.
        let bad = [40u8, 0, 1, 0, 0, 0, 0, 0];
        assert!(matches!(
            parse_bss(&bad),
            Err(ParseError::Truncated {
                need: 40,
                have: 8,
                ..
            })
        ));
    }

    #[test]
    fn last_attribute_without_padding() {
        let mut v = encode_bss(&Bss {
            ssid: None,
            ..base()
        });
        put_attr(&mut v, 99, &[7]); // unknown attribute, 5 bytes + 3 padding
        v.truncate(v.len() - 3);
        assert!(parse_bss(&v).is_ok());
    }

    #[test]
    fn flags_in_type_are_masked() {
        let mut v = Vec::new();
        put_attr(&mut v, bss::BSSID | 0x4000, &[1, 2, 3, 4, 5, 6]);
        put_attr(&mut v, bss::FREQUENCY, &2412u32.to_ne_bytes());
        put_attr(&mut v, bss::SIGNAL_MBM, &(-3000i32).to_ne_bytes());
        put_attr(&mut v, bss::SEEN_MS_AGO, &1u32.to_ne_bytes());
        assert_eq!(parse_bss(&v).unwrap().bssid, MacAddr([1, 2, 3, 4, 5, 6]));
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        fn arb_bss() -> impl Strategy<Value = Bss> {
            (
                any::<[u8; 6]>(),
                1u32..=7125,
                -12_000i32..=3000,
                any::<u32>(),
                proptest::option::of(any::<u64>()),
                proptest::option::of("[ -~]{0,32}"),
            )
                .prop_map(|(m, f, mbm, age, t, ssid)| Bss {
                    bssid: MacAddr(m),
                    frequency_mhz: f,
                    signal_dbm: f64::from(mbm) / 100.0,
                    age_ms: age,
                    last_seen_boottime_ns: t,
                    // Empty SSIDs read back as hidden (None), so generate them as None.
                    ssid: ssid.filter(|s| !s.is_empty()),
                })
        }

        proptest! {
            #[test]
            fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
                let _ = parse_bss(&bytes);
                let _ = parse_scan_message(&bytes);
                let _ = parse_event(&bytes);
                let _ = ssid_from_ies(&bytes);
                let _ = parse_family(&bytes);
            }

            #[test]
            fn encode_parse_roundtrip(b in arb_bss()) {
                prop_assert_eq!(parse_bss(&encode_bss(&b)).unwrap(), b.clone());
                let msg = encode_scan_message(3, &encode_bss(&b));
                prop_assert_eq!(parse_scan_message(&msg).unwrap(), Some(b));
            }

            #[test]
            fn mutated_fixtures_never_panic(
                b in arb_bss(),
                flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            ) {
                let mut v = encode_bss(&b);
                for (i, x) in flips {
                    let i = i.index(v.len());
                    v[i] = x;
                }
                let _ = parse_bss(&v);
            }
        }
    }
}
