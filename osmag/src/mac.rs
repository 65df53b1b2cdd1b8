//! MAC addresses (BSSIDs), compared case-insensitively as the maps mix upper and lower case.

use std::fmt;
use std::str::FromStr;

/// A 48-bit MAC address; BSSIDs in maps, scans and surveys all meet as this type.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct MacAddr(pub [u8; 6]);

/// Why a string is not a MAC address.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid MAC address {0:?}: expected six hex octets like 9c:b2:e8:92:b4:d4")]
pub struct ParseMacError(pub String);

impl MacAddr {
    /// The address with its last hex digit cleared: the BSSIDs one radio of a physical AP
    /// broadcasts (several SSIDs) differ only there, so this keys one radio of one box.
    /// Pooling the radios of one box across bands is `locate`'s job (it needs more evidence).
    pub fn radio_key(self) -> MacAddr {
        let mut b = self.0;
        b[5] &= 0xf0;
        MacAddr(b)
    }
}

impl FromStr for MacAddr {
    type Err = ParseMacError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        let mut out = [0u8; 6];
        let mut parts = t.split([':', '-']);
        for o in out.iter_mut() {
            let p = parts.next().ok_or_else(|| ParseMacError(s.to_string()))?;
            if p.len() != 2 {
                return Err(ParseMacError(s.to_string()));
            }
            *o = u8::from_str_radix(p, 16).map_err(|_| ParseMacError(s.to_string()))?;
        }
        if parts.next().is_some() {
            return Err(ParseMacError(s.to_string()));
        }
        Ok(MacAddr(out))
    }
}

impl fmt::Display for MacAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let b = self.0;
        write!(
            f,
            "{:02x}:{:02x}:{:02x}:{:02x}:{:02x}:{:02x}",
            b[0], b[1], b[2], b[3], b[4], b[5]
        )
    }
}

impl fmt::Debug for MacAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

impl serde::Serialize for MacAddr {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for MacAddr {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_any_case_and_prints_lower() {
        let a: MacAddr = "9C:B2:E8:92:9B:0A".parse().unwrap();
        let b: MacAddr = "9c:b2:e8:92:9b:0a".parse().unwrap();
        assert_eq!(a, b);
        assert_eq!(a.to_string(), "9c:b2:e8:92:9b:0a");
        assert!("9c:b2:e8:92:9b".parse::<MacAddr>().is_err());
        assert!("9c:b2:e8:92:9b:0a:11".parse::<MacAddr>().is_err());
        assert!("zz:b2:e8:92:9b:0a".parse::<MacAddr>().is_err());
    }

    #[test]
    fn one_radio_shares_a_key() {
        let a: MacAddr = "9C:B2:E8:92:9B:20".parse().unwrap();
        let b: MacAddr = "9C:B2:E8:92:9B:25".parse().unwrap();
        let c: MacAddr = "9C:B2:E8:92:9B:15".parse().unwrap();
        assert_eq!(a.radio_key(), b.radio_key());
        assert_ne!(a.radio_key(), c.radio_key());
    }
}
