//! Pure XM430 motion-profile model: time is an argument, nothing reads a clock.
//!
//! The XM430 turns a new Goal Position into a profile from Profile Velocity(112) and
//! Profile Acceleration(108):
//! - velocity-based (default): `Vprf = 0` → step (the servo moves as fast as it can; modelled as a
//!   rectangular profile at the step speed the caller gives); `Vprf ≠ 0, Aprf = 0` → rectangular;
//!   both ≠ 0 → trapezoidal, triangular when `Vprf` is not reached. Units 0.229 rpm and
//!   214.577 rev/min²; the acceleration time is `t1 = 64·Vprf/Aprf` ms.
//! - time-based (Drive Mode bit 2): `Vprf` is the total time in ms, `Aprf` the ramp time in ms
//!   (at most half of `Vprf`).
//!
//! A goal given while moving is planned from the present trajectory position *and velocity*:
//! the model decelerates (overshooting if it must) rather than stopping instantly. That
//! replanning rule is an inference, not documented by ROBOTIS for the velocity-based profile;
//! the time-based profile is planned from rest at the present position.

use crate::control_table::{RPM_PER_UNIT, RPM2_PER_ACCEL_UNIT, TICKS_PER_REV};

// 4096 is exact in f64.
#[allow(clippy::cast_precision_loss)]
const TPR: f64 = TICKS_PER_REV as f64;

/// Velocity units (0.229 rpm) → ticks per second.
#[must_use]
pub fn velocity_units_to_ticks_s(units: f64) -> f64 {
    units * RPM_PER_UNIT / 60.0 * TPR
}

/// Ticks per second → velocity units (0.229 rpm).
#[must_use]
pub fn ticks_s_to_velocity_units(ticks_s: f64) -> f64 {
    ticks_s * 60.0 / TPR / RPM_PER_UNIT
}

/// Acceleration units (214.577 rev/min²) → ticks per second².
#[must_use]
pub fn accel_units_to_ticks_s2(units: f64) -> f64 {
    units * RPM2_PER_ACCEL_UNIT / 3600.0 * TPR
}

/// Kind of profile, as Moving Status(123) bits 4-5 report it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProfileKind {
    /// 00: no profile (step).
    #[default]
    Step,
    /// 01: rectangular (constant velocity).
    Rectangular,
    /// 10: triangular (profile velocity not reached).
    Triangular,
    /// 11: trapezoidal.
    Trapezoidal,
}

impl ProfileKind {
    /// The two bits for Moving Status.
    #[must_use]
    pub fn bits(self) -> u8 {
        match self {
            Self::Step => 0,
            Self::Rectangular => 1,
            Self::Triangular => 2,
            Self::Trapezoidal => 3,
        }
    }
}

/// Profile settings, in control-table units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileParams {
    /// Profile Velocity(112) raw value.
    pub velocity: u32,
    /// Profile Acceleration(108) raw value.
    pub acceleration: u32,
    /// Drive Mode bit 2.
    pub time_based: bool,
    /// Speed used for a step (`velocity == 0`), ticks/s: the servo's top speed.
    pub step_speed_ticks_s: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Segment {
    /// Duration, s.
    dur: f64,
    /// Velocity at the start (ticks/s, signed).
    v: f64,
    /// Acceleration (ticks/s², signed).
    a: f64,
}

/// Position and velocity of a trajectory at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Position, ticks (fractional).
    pub position: f64,
    /// Velocity, ticks/s.
    pub velocity: f64,
    /// True while the profile is still running.
    pub in_progress: bool,
}

/// A planned move: a short list of constant-acceleration segments from a start instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trajectory {
    t0_ns: u64,
    p0: f64,
    goal: f64,
    segs: [Segment; 4],
    n: usize,
    kind: ProfileKind,
}

impl Trajectory {
    /// At rest at `position` (no motion).
    #[must_use]
    pub fn hold(t_ns: u64, position: f64) -> Self {
        Self {
            t0_ns: t_ns,
            p0: position,
            goal: position,
            segs: [Segment::default(); 4],
            n: 0,
            kind: ProfileKind::Step,
        }
    }

    /// Plan a move to `goal` (ticks) starting at `t0_ns` from `position` with `velocity`
    /// (ticks/s).
    #[must_use]
    pub fn plan(t0_ns: u64, position: f64, velocity: f64, goal: f64, p: &ProfileParams) -> Self {
        let mut t = Self::hold(t0_ns, position);
        t.goal = goal;
        let d = goal - position;
        if p.time_based {
            t.plan_time_based(d, p);
            return t;
        }
        let (vmax, amax, kind) = if p.velocity == 0 {
            (p.step_speed_ticks_s, f64::INFINITY, ProfileKind::Step)
        } else if p.acceleration == 0 {
            (
                velocity_units_to_ticks_s(f64::from(p.velocity)),
                f64::INFINITY,
                ProfileKind::Rectangular,
            )
        } else {
            (
                velocity_units_to_ticks_s(f64::from(p.velocity)),
                accel_units_to_ticks_s2(f64::from(p.acceleration)),
                ProfileKind::Trapezoidal,
            )
        };
        t.kind = kind;
        if vmax <= 0.0 || !vmax.is_finite() {
            // Cannot move: treat as an instant step (only reachable with a zero step speed).
            t.n = 0;
            t.p0 = goal;
            return t;
        }
        if amax.is_infinite() {
            if d != 0.0 {
                t.push(d.abs() / vmax, vmax * d.signum(), 0.0);
            }
            return t;
        }
        let mut p0 = position;
        let mut v0 = velocity;
        // Moving away from the goal, or too fast to stop before it: brake to rest first.
        let s = d.signum();
        let stop_dist = v0 * v0 / (2.0 * amax);
        let toward = v0 * s;
        if (d == 0.0 && v0 != 0.0) || toward < 0.0 || stop_dist > d.abs() {
            let dur = v0.abs() / amax;
            t.push(dur, v0, -amax * v0.signum());
            p0 += v0 * dur / 2.0;
            v0 = 0.0;
        }
        let d = goal - p0;
        if d == 0.0 {
            return t;
        }
        let s = d.signum();
        let dist = d.abs();
        let v = v0.abs(); // now ≥ 0 toward the goal
        let vp = (amax * dist + v * v / 2.0).sqrt();
        if vp > vmax {
            if v > vmax {
                t.push((v - vmax) / amax, s * v, -s * amax);
            } else {
                t.push((vmax - v) / amax, s * v, s * amax);
            }
            // Distance left after the ramp to vmax (up or down) and the final ramp to rest.
            let cruise =
                dist - (v * v - vmax * vmax).abs() / (2.0 * amax) - vmax * vmax / (2.0 * amax);
            t.push(cruise.max(0.0) / vmax, s * vmax, 0.0);
            t.push(vmax / amax, s * vmax, -s * amax);
        } else {
            t.push((vp - v) / amax, s * v, s * amax);
            t.push(vp / amax, s * vp, -s * amax);
            t.kind = ProfileKind::Triangular;
        }
        t
    }

    fn plan_time_based(&mut self, d: f64, p: &ProfileParams) {
        let total = f64::from(p.velocity) / 1000.0;
        let ramp = (f64::from(p.acceleration) / 1000.0).min(total / 2.0);
        if total <= 0.0 || d == 0.0 {
            self.kind = ProfileKind::Step;
            if d != 0.0 && p.step_speed_ticks_s > 0.0 {
                self.push(
                    d.abs() / p.step_speed_ticks_s,
                    p.step_speed_ticks_s * d.signum(),
                    0.0,
                );
            }
            return;
        }
        let s = d.signum();
        if ramp <= 0.0 {
            self.kind = ProfileKind::Rectangular;
            self.push(total, d / total, 0.0);
            return;
        }
        let v = d.abs() / (total - ramp);
        let a = v / ramp;
        self.kind = if total - 2.0 * ramp > 0.0 {
            ProfileKind::Trapezoidal
        } else {
            ProfileKind::Triangular
        };
        self.push(ramp, 0.0, s * a);
        self.push(total - 2.0 * ramp, s * v, 0.0);
        self.push(ramp, s * v, -s * a);
    }

    fn push(&mut self, dur: f64, v: f64, a: f64) {
        if let Some(slot) = self.segs.get_mut(self.n)
            && dur > 0.0
            && dur.is_finite()
        {
            *slot = Segment { dur, v, a };
            self.n += 1;
        }
    }

    /// The goal, ticks.
    #[must_use]
    pub fn goal(&self) -> f64 {
        self.goal
    }

    /// Profile kind.
    #[must_use]
    pub fn kind(&self) -> ProfileKind {
        self.kind
    }

    /// Total duration, s.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.segs.iter().take(self.n).map(|s| s.dur).sum()
    }

    /// Instant the profile ends, ns.
    #[must_use]
    pub fn end_ns(&self) -> u64 {
        // Durations are non-negative and far below u64 ns.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let d = (self.duration_s() * 1e9).ceil() as u64;
        self.t0_ns.saturating_add(d)
    }

    /// Position and velocity at `t_ns` (before the start: the start state).
    #[must_use]
    pub fn sample(&self, t_ns: u64) -> Sample {
        // ns differences of a run are far below 2^53.
        #[allow(clippy::cast_precision_loss)]
        let mut dt = t_ns.saturating_sub(self.t0_ns) as f64 / 1e9;
        let mut p = self.p0;
        for seg in self.segs.iter().take(self.n) {
            if dt < seg.dur {
                return Sample {
                    position: p + seg.v * dt + 0.5 * seg.a * dt * dt,
                    velocity: seg.v + seg.a * dt,
                    in_progress: true,
                };
            }
            p += seg.v * seg.dur + 0.5 * seg.a * seg.dur * seg.dur;
            dt -= seg.dur;
        }
        Sample {
            position: self.goal,
            velocity: 0.0,
            in_progress: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(v: u32, a: u32) -> ProfileParams {
        ProfileParams {
            velocity: v,
            acceleration: a,
            time_based: false,
            step_speed_ticks_s: 3000.0,
        }
    }

    #[test]
    fn acceleration_time_matches_the_manual_formula() {
        // t1 = 64 * Vprf / Aprf ms.
        let (v, a) = (100, 20);
        let t = Trajectory::plan(0, 0.0, 0.0, 100_000.0, &params(v, a));
        assert_eq!(t.kind(), ProfileKind::Trapezoidal);
        let t1_ms = 64.0 * f64::from(v) / f64::from(a);
        let vmax = velocity_units_to_ticks_s(f64::from(v));
        let at_t1 = t.sample((t1_ms * 1e6) as u64);
        // 64 is a rounding of 64.03 in the manual; allow 0.1 %.
        assert!((at_t1.velocity - vmax).abs() / vmax < 1e-3, "{at_t1:?}");
        let end = t.sample(t.end_ns());
        assert_eq!(end.position, 100_000.0);
        assert!(!end.in_progress);
    }

    #[test]
    fn triangular_when_velocity_not_reached() {
        let t = Trajectory::plan(0, 0.0, 0.0, 50.0, &params(200, 10));
        assert_eq!(t.kind(), ProfileKind::Triangular);
        let mid = t.sample(t.end_ns() / 2);
        assert!((mid.position - 25.0).abs() < 0.5, "{mid:?}");
        assert!(mid.velocity < velocity_units_to_ticks_s(200.0));
    }

    #[test]
    fn rectangular_and_step() {
        let t = Trajectory::plan(1_000, 10.0, 0.0, -4086.0, &params(100, 0));
        assert_eq!(t.kind(), ProfileKind::Rectangular);
        let v = velocity_units_to_ticks_s(100.0);
        assert!((t.duration_s() - 4096.0 / v).abs() < 1e-9);
        assert!((t.sample(2_000).velocity + v).abs() < 1e-9);
        let s = Trajectory::plan(0, 0.0, 0.0, 3000.0, &params(0, 0));
        assert_eq!(s.kind(), ProfileKind::Step);
        assert!((s.duration_s() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn replanning_while_moving_is_continuous() {
        let p = params(100, 20);
        let first = Trajectory::plan(0, 0.0, 0.0, 20_000.0, &p);
        let t_mid = first.end_ns() / 3;
        let s = first.sample(t_mid);
        assert!(s.velocity > 0.0);
        // New goal behind the present position: brake, reverse, arrive.
        let second = Trajectory::plan(t_mid, s.position, s.velocity, 0.0, &p);
        let just_after = second.sample(t_mid + 1_000);
        assert!((just_after.position - s.position).abs() < 1.0);
        assert!((just_after.velocity - s.velocity).abs() < 10.0);
        let mut last = s.position;
        let mut max_pos = s.position;
        let mut t = t_mid;
        while t < second.end_ns() {
            let x = second.sample(t);
            assert!((x.position - last).abs() < 50.0, "jump at {t}");
            last = x.position;
            max_pos = max_pos.max(x.position);
            t += 1_000_000;
        }
        assert!(max_pos > s.position, "overshoots while braking");
        assert_eq!(second.sample(second.end_ns()).position, 0.0);
        // Goal = present position while moving (a stop): brakes and comes back.
        let hold = Trajectory::plan(t_mid, s.position, s.velocity, s.position, &p);
        assert!(hold.duration_s() > 0.0);
        assert_eq!(hold.sample(hold.end_ns()).position, s.position);
    }

    #[test]
    fn faster_than_new_profile_velocity_slows_down() {
        let v0 = velocity_units_to_ticks_s(200.0);
        let t = Trajectory::plan(0, 0.0, v0, 1.0e6, &params(50, 20));
        let s = t.sample(t.end_ns() / 2);
        assert!((s.velocity - velocity_units_to_ticks_s(50.0)).abs() < 1e-6);
        assert_eq!(t.sample(t.end_ns()).position, 1.0e6);
    }

    #[test]
    fn time_based_profile_takes_the_given_time() {
        let p = ProfileParams {
            velocity: 2000,
            acceleration: 500,
            time_based: true,
            step_speed_ticks_s: 3000.0,
        };
        let t = Trajectory::plan(0, 100.0, 0.0, 4196.0, &p);
        assert!((t.duration_s() - 2.0).abs() < 1e-9);
        assert_eq!(t.kind(), ProfileKind::Trapezoidal);
        let mid = t.sample(1_000_000_000);
        assert!((mid.position - 2148.0).abs() < 1e-6);
    }

    #[test]
    fn deterministic_function_of_time() {
        let p = params(80, 15);
        let t = Trajectory::plan(5, 1.0, 0.0, 9000.0, &p);
        let a = t.sample(700_000_000);
        let b = t.sample(700_000_000);
        assert_eq!(a, b);
        assert_eq!(t.sample(0), t.sample(5));
    }
}
