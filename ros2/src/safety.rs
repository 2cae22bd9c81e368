//! Safety on both sides of the wire: staleness watchdogs, velocity clamping and the
//! emergency stop. Each is a small state machine with its clock passed in, so it is tested
//! without a network or a real clock.

use roep_msgs::Twist;
use roep_sim::base::BaseLimits;

/// Fires when nothing has been fed for longer than `limit` seconds. Before the first feed it
/// counts from `armed_at`, so a topic that never speaks is stale too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Watchdog {
    /// Longest allowed silence, seconds.
    pub limit: f64,
    last: f64,
}

impl Watchdog {
    /// A watchdog allowing `limit` seconds of silence, counting from `armed_at` until the first feed.
    pub fn new(limit: f64, armed_at: f64) -> Self {
        Watchdog { limit, last: armed_at }
    }
    /// Records data heard at `now`; a time earlier than the last feed does not rewind it.
    pub fn feed(&mut self, now: f64) {
        self.last = self.last.max(now);
    }
    /// Seconds of silence at `now`.
    pub fn silent(&self, now: f64) -> f64 {
        (now - self.last).max(0.0)
    }
    /// Whether the silence at `now` exceeds `limit`.
    pub fn stale(&self, now: f64) -> bool {
        self.silent(now) > self.limit
    }
}

/// A twist within the velocity limits: non-finite components read as zero, the planar speed is
/// scaled down to `max_linear` (keeping the direction), `wz` is clamped, and the components a
/// planar base cannot follow (z, roll, pitch) are zeroed.
pub fn clamp_twist(t: &Twist, limits: &BaseLimits) -> Twist {
    let f = |v: f64| if v.is_finite() { v } else { 0.0 };
    let (mut vx, mut vy) = (f(t.linear.x), f(t.linear.y));
    let s = vx.hypot(vy);
    if s > limits.max_linear {
        vx *= limits.max_linear / s;
        vy *= limits.max_linear / s;
    }
    Twist::planar(vx, vy, f(t.angular.z).clamp(-limits.max_angular, limits.max_angular))
}

/// The emergency stop as seen on its topic: `true` engages it, `false` releases it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EStop {
    engaged: bool,
    /// How many times it was engaged (a release does not erase that it happened).
    pub trips: u32,
}

impl EStop {
    /// Applies a message from the e-stop topic: `true` engages, `false` releases; counts each new engagement.
    pub fn update(&mut self, engaged: bool) {
        if engaged && !self.engaged {
            self.trips += 1;
        }
        self.engaged = engaged;
    }
    /// Whether the emergency stop is engaged now.
    pub fn engaged(&self) -> bool {
        self.engaged
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn watchdog_fires_after_the_limit_and_resets_on_feed() {
        let mut w = Watchdog::new(0.5, 10.0);
        assert!(!w.stale(10.4));
        assert!(w.stale(10.6), "silent from arming");
        w.feed(10.6);
        assert!(!w.stale(11.0));
        assert!(w.stale(11.2));
        w.feed(9.0);
        assert!((w.silent(11.2) - 0.6).abs() < 1e-12, "an old stamp does not rewind the watchdog");
    }

    #[test]
    fn estop_counts_engagements() {
        let mut e = EStop::default();
        e.update(true);
        e.update(true);
        assert!(e.engaged());
        e.update(false);
        assert!(!e.engaged());
        e.update(true);
        assert_eq!(e.trips, 2);
    }

    proptest! {
        #[test]
        fn clamped_twists_are_admitted_and_keep_their_direction(
            vx in -5.0f64..5.0, vy in -5.0f64..5.0, wz in -10.0f64..10.0, z in -1.0f64..1.0
        ) {
            let l = BaseLimits::default();
            let mut t = Twist::planar(vx, vy, wz);
            t.linear.z = z;
            t.angular.x = z;
            let c = clamp_twist(&t, &l);
            prop_assert!(l.admits(&c));
            prop_assert_eq!(c.linear.z, 0.0);
            prop_assert_eq!(c.angular.x, 0.0);
            // Direction kept: the clamped planar velocity is a non-negative multiple of the input.
            prop_assert!((c.linear.x * vy - c.linear.y * vx).abs() < 1e-9);
            prop_assert!(c.linear.x * vx >= 0.0 && c.linear.y * vy >= 0.0);
            if vx.hypot(vy) <= l.max_linear && wz.abs() <= l.max_angular {
                prop_assert_eq!((c.linear.x, c.linear.y, c.angular.z), (vx, vy, wz));
            }
        }
    }

    #[test]
    fn non_finite_commands_read_as_zero() {
        let t = Twist::planar(f64::NAN, f64::INFINITY, f64::NEG_INFINITY);
        assert!(clamp_twist(&t, &BaseLimits::default()).is_zero());
    }
}
