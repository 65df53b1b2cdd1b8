//! WiFi bands as osmAG tags name them.

use serde::{Deserialize, Serialize};

/// WiFi band, because 2.4 / 5 / 5.8 GHz attenuate differently through walls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Band {
    /// 2.4 GHz ISM band (2400–2500 MHz).
    #[serde(rename = "2.4G")]
    G2_4,
    /// Lower 5 GHz (UNII-1/2, 5150–5350 MHz), the band the paper's code uses.
    #[serde(rename = "5G")]
    G5,
    /// Upper 5 GHz (UNII-2e/3, 5470–5900 MHz).
    #[serde(rename = "5.8G")]
    G5_8,
    /// 6 GHz (5925–7125 MHz), seen on WiFi 6E hardware.
    #[serde(rename = "6G")]
    G6,
}

impl Band {
    /// Classifies a channel centre frequency so readings can be matched to per-band parameters.
    pub fn from_mhz(mhz: u32) -> Option<Band> {
        match mhz {
            2400..=2500 => Some(Band::G2_4),
            5150..=5350 => Some(Band::G5),
            5351..=5924 => Some(Band::G5_8),
            5925..=7125 => Some(Band::G6),
            _ => None,
        }
    }

    /// The label used in osmAG tags (`osmAG:WiFi:BSSID:<label>:<k>`).
    pub fn label(self) -> &'static str {
        match self {
            Band::G2_4 => "2.4G",
            Band::G5 => "5G",
            Band::G5_8 => "5.8G",
            Band::G6 => "6G",
        }
    }

    /// Parses the osmAG tag label, so map files and code agree on one spelling.
    pub fn from_label(s: &str) -> Option<Band> {
        match s {
            "2.4G" | "2G" | "2.4" => Some(Band::G2_4),
            "5G" | "5" => Some(Band::G5),
            "5.8G" | "5.8" => Some(Band::G5_8),
            "6G" | "6" => Some(Band::G6),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_classify() {
        assert_eq!(Band::from_mhz(2437), Some(Band::G2_4));
        assert_eq!(Band::from_mhz(5180), Some(Band::G5));
        assert_eq!(Band::from_mhz(5320), Some(Band::G5));
        assert_eq!(Band::from_mhz(5745), Some(Band::G5_8));
        assert_eq!(Band::from_mhz(900), None);
        for b in [Band::G2_4, Band::G5, Band::G5_8, Band::G6] {
            assert_eq!(Band::from_label(b.label()), Some(b));
        }
    }
}
