//! [`Clock`]: the run's time. Every node takes "now" from it, never from the
//! wall directly, so a simulated robot, rig and camera can run the whole
//! procedure faster than real time and still agree on every stamp.
//!
//! Contract: `now_ns() = origin_ns + (wall_ns - origin_ns) * rate`. The
//! launcher picks `origin_ns` (the wall time at the start of the run) once
//! and hands the same clock to every node in its resolved config, so the
//! processes need no messages to stay in step. With `rate = 1` the clock is
//! the wall clock (nanoseconds since the Unix epoch).

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// The run's clock (see the module docs). `Copy`; cheap to ask.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clock {
    /// Run time per wall time (1 = real time).
    pub rate: f64,
    /// Wall time (ns since the Unix epoch) at which run time equals wall time.
    pub origin_ns: u64,
}

impl Default for Clock {
    fn default() -> Self {
        Self::wall()
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

impl Clock {
    /// The wall clock.
    pub fn wall() -> Self {
        Self {
            rate: 1.0,
            origin_ns: 0,
        }
    }

    /// A clock that runs `rate` times faster than the wall from now on.
    /// A rate that is not finite and positive is taken as 1.
    pub fn starting_now(rate: f64) -> Self {
        Self {
            rate: if rate.is_finite() && rate > 0.0 {
                rate
            } else {
                1.0
            },
            origin_ns: wall_ns(),
        }
    }

    /// Run time now, ns since the Unix epoch.
    pub fn now_ns(&self) -> u64 {
        self.at_wall(wall_ns())
    }

    /// Run time at wall time `wall_ns`.
    pub fn at_wall(&self, wall_ns: u64) -> u64 {
        if self.rate == 1.0 {
            return wall_ns;
        }
        let dt = wall_ns.saturating_sub(self.origin_ns) as f64 * self.rate;
        self.origin_ns.saturating_add(dt as u64)
    }

    /// How long `run` of run time takes on the wall.
    pub fn wall_duration(&self, run: Duration) -> Duration {
        run.div_f64(self.rate)
    }

    /// How much run time passes in `wall` of wall time.
    pub fn run_duration(&self, wall: Duration) -> Duration {
        wall.mul_f64(self.rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fast_clock_scales_wall_time_from_its_origin() {
        let c = Clock {
            rate: 20.0,
            origin_ns: 1_000_000_000,
        };
        assert_eq!(c.at_wall(1_000_000_000), 1_000_000_000);
        assert_eq!(c.at_wall(1_500_000_000), 11_000_000_000);
        assert_eq!(
            c.wall_duration(Duration::from_secs(10)),
            Duration::from_millis(500)
        );
        assert_eq!(
            c.run_duration(Duration::from_millis(50)),
            Duration::from_secs(1)
        );
        assert_eq!(Clock::wall().at_wall(42), 42);
    }

    #[test]
    fn a_bad_rate_falls_back_to_real_time() {
        assert_eq!(Clock::starting_now(f64::NAN).rate, 1.0);
        assert_eq!(Clock::starting_now(-3.0).rate, 1.0);
    }
}
