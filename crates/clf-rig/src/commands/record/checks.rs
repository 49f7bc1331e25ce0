//! The start-up checks of `record`: what the gauge and the servo show before homing and taring.

use crate::config::Config;

/// What the start-up checks object to, each naming its reading (empty: all clear).
pub(super) fn startup_findings(
    cfg: &Config,
    screw: &actuator::units::BallScrew,
    found: &actuator::driver::ServoCondition,
    preload_n: Option<f64>,
    home_ticks: Option<i64>,
) -> Vec<String> {
    let s = &cfg.startup_checks;
    let mut out = Vec::new();
    match preload_n {
        Some(f) if f.is_nan() || f.abs() > s.preload_n => out.push(format!(
            "gauge reads {f:.4} N before taring, more than startup_checks.preload_n ({} N): the probe is loaded",
            s.preload_n
        )),
        Some(_) => {}
        None => out.push("gauge gave no first reading".to_string()),
    }
    let offset_mm = screw
        .ticks_to_mm(i64::from(found.goal_ticks) - i64::from(found.present_ticks))
        .abs();
    if found.moving {
        out.push(format!(
            "servo is moving (Present Position {} ticks, Goal Position {} ticks)",
            found.present_ticks, found.goal_ticks
        ));
    } else if found.torque_enabled && (offset_mm.is_nan() || offset_mm > s.goal_tolerance_mm) {
        out.push(format!(
            "servo holds torque with its goal {offset_mm:.3} mm from its position, more than startup_checks.goal_tolerance_mm ({} mm)",
            s.goal_tolerance_mm
        ));
    }
    if let Some(home) = home_ticks {
        let mm = screw.ticks_to_mm(i64::from(found.present_ticks) - home);
        let (lo, hi) = (cfg.safety.travel_min_mm, cfg.safety.travel_max_mm);
        let (start, tol) = (
            cfg.protocol.start_position_mm,
            cfg.protocol.return_tolerance_mm,
        );
        if !(lo..=hi).contains(&mm) {
            out.push(format!(
                "servo at {mm:.3} mm from home (--home-ticks {home}) is outside the travel limits [{lo}, {hi}] mm"
            ));
        } else if (mm - start).abs() > tol {
            out.push(format!(
                "servo at {mm:.3} mm from home (--home-ticks {home}) is not at the start position {start} mm (protocol.return_tolerance_mm {tol})"
            ));
        }
    }
    if found.hardware_error != 0 {
        out.push(format!(
            "servo reports hardware error status 0x{:02X}",
            found.hardware_error
        ));
    }
    if found.watchdog_expired() && !out.is_empty() {
        out.push(
            "the servo's Bus Watchdog had expired: its previous host went silent with torque on"
                .to_string(),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use actuator::driver::ServoCondition;

    fn idle() -> ServoCondition {
        ServoCondition {
            torque_enabled: false,
            moving: false,
            present_ticks: 1000,
            goal_ticks: 50_000,
            hardware_error: 0,
            bus_watchdog: Some(0),
        }
    }

    #[test]
    fn start_up_checks_name_each_reading() {
        let cfg = Config::default();
        let screw = crate::rig::motor_driver_config(&cfg).screw;
        // A free probe and a servo at rest without torque (its old goal does not matter).
        assert!(startup_findings(&cfg, &screw, &idle(), Some(0.004), None).is_empty());
        // Loaded probe.
        let f = startup_findings(&cfg, &screw, &idle(), Some(0.0812), None);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("0.0812 N") && f[0].contains("startup_checks.preload_n"));
        // A negative reading counts as well (the probe pulled), and so does no reading.
        assert_eq!(
            startup_findings(&cfg, &screw, &idle(), Some(-0.05), None).len(),
            1
        );
        assert_eq!(startup_findings(&cfg, &screw, &idle(), None, None).len(), 1);
        // Torque on with the goal 2048 ticks (1 mm on a 2 mm lead) away: something drives it.
        let driven = ServoCondition {
            torque_enabled: true,
            goal_ticks: 1000 + 2048,
            ..idle()
        };
        let f = startup_findings(&cfg, &screw, &driven, Some(0.0), None);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("1.000 mm"), "{f:?}");
        // ...but holding its own position is fine.
        let holding = ServoCondition {
            torque_enabled: true,
            goal_ticks: 1010,
            ..idle()
        };
        assert!(startup_findings(&cfg, &screw, &holding, Some(0.0), None).is_empty());
        // Moving, with a hardware error, and a lapsed watchdog named beside them.
        let moving = ServoCondition {
            moving: true,
            hardware_error: 0x20,
            bus_watchdog: Some(-1),
            ..idle()
        };
        let f = startup_findings(&cfg, &screw, &moving, Some(0.0), None);
        assert_eq!(f.len(), 3, "{f:?}");
        assert!(f[0].contains("servo is moving"));
        assert!(f[1].contains("0x20"));
        assert!(f[2].contains("Bus Watchdog"));
        // A lapsed watchdog alone is only logged.
        let lapsed = ServoCondition {
            bus_watchdog: Some(-1),
            ..idle()
        };
        assert!(startup_findings(&cfg, &screw, &lapsed, Some(0.0), None).is_empty());
        // With a home given: present 1000 ticks. At the start position (0 mm) passes...
        assert!(startup_findings(&cfg, &screw, &idle(), Some(0.0), Some(1000)).is_empty());
        // ...14 mm out (the approach's end) is not the start, 20 mm is beyond the travel limits.
        let f = startup_findings(&cfg, &screw, &idle(), Some(0.0), Some(1000 - 14 * 2048));
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(
            f[0].contains("14.000 mm") && f[0].contains("start position"),
            "{f:?}"
        );
        let f = startup_findings(&cfg, &screw, &idle(), Some(0.0), Some(1000 - 20 * 2048));
        assert!(f[0].contains("outside the travel limits"), "{f:?}");
    }
}
