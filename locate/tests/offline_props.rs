//! Property tests of the offline phase's invariants.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use locate::hygiene::{HygieneOptions, clean};
use locate::model::PathLoss;
use locate::survey::{Pose, Reading, Survey};
use osmag::MacAddr;
use proptest::prelude::*;

fn reading() -> impl Strategy<Value = Reading> {
    (
        0u8..6,
        prop_oneof![
            -130.0f64..30.0,
            Just(f64::NAN),
            Just(17.0),
            (-90i32..-20).prop_map(|v| f64::from(v) + 1.0 / 3.0)
        ],
        prop_oneof![Just(2437u32), Just(5180u32)],
    )
        .prop_map(|(m, v, f)| Reading {
            bssid: MacAddr([2, 0, 0, 0, 0, m]),
            rssi_dbm: v,
            freq_mhz: Some(f),
        })
}

proptest! {
    /// Every reading is either kept or counted by exactly one rule, and what is kept is
    /// finite, inside the plausible range, and unique per BSSID and pose.
    #[test]
    fn hygiene_accounts_for_every_reading(poses in proptest::collection::vec(proptest::collection::vec(reading(), 0..20), 0..8)) {
        let s = Survey {
            poses: poses
                .into_iter()
                .enumerate()
                .map(|(i, readings)| Pose {
                    id: i as i64,
                    xy: [0.0, 0.0],
                    level: 1,
                    yaw: None,
                    time_start_ns: None,
                    learn: false,
                    readings,
                })
                .collect(),
        };
        let o = HygieneOptions::default();
        let (c, r) = clean(&s, &o);
        prop_assert_eq!(r.readings_in, s.reading_count());
        prop_assert_eq!(r.readings_out, c.reading_count());
        prop_assert_eq!(
            r.readings_in,
            r.readings_out + r.non_finite + r.too_strong + r.below_noise_floor
                + r.contaminated_average + r.duplicates_merged
        );
        for p in &c.poses {
            for (i, x) in p.readings.iter().enumerate() {
                prop_assert!(x.rssi_dbm.is_finite());
                prop_assert!(x.rssi_dbm < o.max_plausible_dbm && x.rssi_dbm > o.noise_floor_dbm);
                prop_assert!(p.readings[..i].iter().all(|y| y.bssid != x.bssid));
            }
        }
    }

    /// Eq. 6/8 invert eq. 1 for any parameters, distance, walls and floors.
    #[test]
    fn distance_inverts_rssi(rssi0 in -50.0f64..-20.0, n in 1.5f64..4.0, w in 0.0f64..15.0,
                             fl in 0.0f64..25.0, d in 0.5f64..200.0, walls in 0usize..8, floors in 0u32..3) {
        let p = PathLoss { rssi0, n, wall_db: w, floor_db: fl, max_walls: None, sigma_db: 4.0 };
        let r = p.rssi(d, walls, floors);
        prop_assert!((p.distance(r, walls, floors) - d).abs() < 1e-6 * d.max(1.0));
    }
}
