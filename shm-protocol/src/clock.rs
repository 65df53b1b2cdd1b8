//! The three clocks a fix is stamped with, read in one place so publisher and tests agree.

use rustix::time::{ClockId, Timespec, clock_gettime};

/// One reading of each clock taken back to back, so a fix carries consistent stamps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamps {
    /// CLOCK_BOOTTIME, ns.
    pub boottime_ns: u64,
    /// CLOCK_MONOTONIC, ns.
    pub monotonic_ns: u64,
    /// CLOCK_REALTIME, ns since the Unix epoch.
    pub unix_ns: i64,
}

impl Stamps {
    /// Reads all three clocks now.
    pub fn now() -> Stamps {
        Stamps {
            boottime_ns: boottime_ns(),
            monotonic_ns: monotonic_ns(),
            unix_ns: unix_ns(),
        }
    }
}

fn to_ns(t: Timespec) -> i128 {
    i128::from(t.tv_sec) * 1_000_000_000 + i128::from(t.tv_nsec)
}

fn clamp_u64(v: i128) -> u64 {
    u64::try_from(v.max(0)).unwrap_or(u64::MAX)
}

/// CLOCK_BOOTTIME in ns: the kernel's scan timestamps use it and it survives suspend.
pub fn boottime_ns() -> u64 {
    clamp_u64(to_ns(clock_gettime(ClockId::Boottime)))
}

/// CLOCK_MONOTONIC in ns: the clock most robot fusion stacks stamp sensor data with.
pub fn monotonic_ns() -> u64 {
    clamp_u64(to_ns(clock_gettime(ClockId::Monotonic)))
}

/// CLOCK_REALTIME in ns since the Unix epoch: for humans and logs only (it can jump).
pub fn unix_ns() -> i64 {
    let v = to_ns(clock_gettime(ClockId::Realtime));
    i64::try_from(v).unwrap_or(if v < 0 { i64::MIN } else { i64::MAX })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn clocks_are_sane_and_ordered() {
        let a = Stamps::now();
        let b = Stamps::now();
        assert!(b.monotonic_ns >= a.monotonic_ns);
        assert!(b.boottime_ns >= a.boottime_ns);
        // boottime counts suspend on top of monotonic, never less
        assert!(a.boottime_ns + 1_000_000 >= a.monotonic_ns);
        // after 2020-01-01
        assert!(a.unix_ns > 1_577_836_800_000_000_000);
        let sys = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i64;
        assert!((sys - a.unix_ns).abs() < 5_000_000_000);
    }
}
