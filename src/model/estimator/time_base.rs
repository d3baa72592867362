//! The filter's time base: a driver's stamps (integer nanoseconds of its clock, as a ROS
//! `builtin_interfaces/Time` is `sec·10⁹ + nanosec`) as the filter's seconds since an origin.
//!
//! A driver stamps with the ROS clock, about 1.8e9 s since 1970: there an `f64` of seconds
//! resolves 0.24 µs, a 1 ms physics step is not a whole number of its steps, and the grid
//! arithmetic breaks down. The filter therefore runs on seconds since an origin (the first
//! stamp, or a whole second before it), where an `f64` resolves a millisecond step to 1e-16 of
//! itself whatever the clock's epoch: the difference of two stamps is taken in integers,
//! exactly, and only then turned into seconds.

/// An origin on a clock of integer nanoseconds, and the filter's seconds since it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TimeBase {
    origin_ns: i64,
}

/// Nanoseconds per second.
const NS: i64 = 1_000_000_000;

impl TimeBase {
    /// The time base whose second 0 is the stamp `origin_ns` \[ns\].
    pub const fn at(origin_ns: i64) -> Self {
        Self { origin_ns }
    }

    /// The origin \[ns\].
    pub const fn origin_ns(&self) -> i64 {
        self.origin_ns
    }

    /// The seconds since the origin of the stamp `stamp_ns` \[ns\]: the difference exact in
    /// integers, then the `f64` nearest to it in seconds (so the same for the same
    /// difference at any epoch; exact to the nanosecond over 104 days either way).
    pub fn seconds(&self, stamp_ns: i64) -> f64 {
        stamp_ns.saturating_sub(self.origin_ns) as f64 / NS as f64
    }

    /// The stamp \[ns\] of `t` seconds since the origin, to the nearest nanosecond.
    pub fn stamp_ns(&self, t: f64) -> i64 {
        self.origin_ns
            .saturating_add((t * NS as f64).round() as i64)
    }

    /// `t` seconds since the origin as seconds of the clock, for display and coarse
    /// comparisons (an `f64`: to 0.24 µs at the present epoch).
    pub fn clock_seconds(&self, t: f64) -> f64 {
        let whole = self.origin_ns.div_euclid(NS);
        let part = self.origin_ns.rem_euclid(NS) as f64 / NS as f64;
        whole as f64 + (part + t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2026-12-24T00:00:00Z and 2100-01-01T00:00:00Z, s since 1970 (`date -u -d … +%s`).
    const PRESENT_S: i64 = 1_798_070_400;
    const Y2100_S: i64 = 4_102_444_800;

    #[test]
    fn the_same_spacing_gives_the_same_seconds_at_any_epoch() {
        for epoch_s in [0, 1_000_000, PRESENT_S, Y2100_S] {
            let origin = epoch_s * NS + 123_456_789;
            let base = TimeBase::at(origin);
            // 1 ms, 5 ms and a stamp 1 ns after a step: exact in integers, then rounded once.
            assert_eq!(base.seconds(origin + 1_000_000), 0.001);
            assert_eq!(base.seconds(origin + 5_000_000), 0.005);
            assert_eq!(base.seconds(origin + 5_000_001), 0.005_000_001);
            assert_eq!(base.seconds(origin - 2 * NS), -2.0);
            // Back to the stamp to the nanosecond, over a day of 1 kHz steps.
            for k in [0_i64, 1, 999, 86_400_000] {
                let t = k as f64 * 1e-3;
                assert_eq!(base.stamp_ns(t), origin + k * 1_000_000, "k = {k}");
            }
        }
        // What an f64 of seconds since 1970 would do to the same 5 ms: off by tenths of a µs.
        let naive = (PRESENT_S as f64 + 0.123_456_789 + 0.005) - (PRESENT_S as f64 + 0.123_456_789);
        assert!((naive - 0.005).abs() > 1e-8, "{naive}");
    }

    #[test]
    fn clock_seconds_are_the_stamp_to_the_f64_s_resolution() {
        let base = TimeBase::at(PRESENT_S * NS + 500_000_000);
        let t = base.clock_seconds(0.25);
        assert!((t - (PRESENT_S as f64 + 0.75)).abs() <= 2.4e-7, "{t}");
        assert_eq!(TimeBase::default().clock_seconds(0.25), 0.25);
    }
}
