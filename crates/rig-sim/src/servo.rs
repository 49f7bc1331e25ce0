//! The actuator crate's simulated XM430 as the rig's motor: its trajectory drives the
//! mechanics, and the tendon tension comes back as its Present Current.

use serde::{Deserialize, Serialize};

use crate::virtual_rig::MotorSource;

/// Tendon tension → motor current.
///
/// `I = I_0 + T·lead/(2π·η·k_t)`: the screw turns the tension into a motor torque
/// `T·lead/(2π·η)`, and the XM430's torque constant `k_t` turns torque into current. With the
/// defaults the tension adds well under 1 mA per newton, so Present Current is dominated by the
/// no-load current: on the real rig current is a poor force signal, and the model says so.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurrentModel {
    /// Current while holding or moving without load, mA. Default 60 (assumed).
    pub no_load_ma: f64,
    /// Motor torque constant, N·m/A. Default 1.78 (XM430-W350: 4.1 N·m stall at 2.3 A, datasheet
    /// figures from memory).
    pub torque_constant_nm_per_a: f64,
    /// Ball-screw efficiency. Default 0.9 (assumed).
    pub efficiency: f64,
    /// Ball-screw lead, mm/rev. Default 2 (as `tendon.screw_lead_mm_per_rev`).
    pub lead_mm_per_rev: f64,
}

impl Default for CurrentModel {
    fn default() -> Self {
        Self {
            no_load_ma: 60.0,
            torque_constant_nm_per_a: 1.78,
            efficiency: 0.9,
            lead_mm_per_rev: 2.0,
        }
    }
}

impl CurrentModel {
    /// Motor current for a tendon tension, mA.
    pub fn current_ma(&self, tension_n: f64) -> f64 {
        let torque =
            tension_n * self.lead_mm_per_rev * 1e-3 / (std::f64::consts::TAU * self.efficiency);
        self.no_load_ma + torque / self.torque_constant_nm_per_a * 1e3
    }
}

/// The simulated servo as a [`MotorSource`]: position from its trajectory (ticks relative to
/// where it stood when the rig started, times `direction`), tension back as load current.
#[derive(Debug, Clone)]
pub struct ServoMotor {
    handle: actuator::sim::SimHandle,
    home_ticks: f64,
    direction: f64,
    current: CurrentModel,
}

impl ServoMotor {
    /// Adapter for `handle`; `direction` is +1 when increasing ticks pull the tendon.
    pub fn new(handle: actuator::sim::SimHandle, direction: f64, current: CurrentModel) -> Self {
        let home_ticks = handle.snapshot().position_exact;
        Self {
            handle,
            home_ticks,
            direction,
            current,
        }
    }
}

impl MotorSource for ServoMotor {
    fn position_ticks(&mut self, t_ns: u64) -> f64 {
        (self.handle.snapshot_at(t_ns).position_exact - self.home_ticks) * self.direction
    }
    fn report_tension(&mut self, tension_n: f64) {
        self.handle
            .set_load_current_ma(self.current.current_ma(tension_n));
    }
}

/// The XM430's Baud Rate(8) code for `baud` bits per second (None: the XM430 cannot).
pub fn xm430_baud_code(baud: u32) -> Option<u8> {
    actuator::control_table::baud_code(baud)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baud_codes_round_trip_and_unknown_rates_have_none() {
        assert_eq!(xm430_baud_code(57_600), Some(1));
        assert_eq!(xm430_baud_code(1_000_000), Some(3));
        assert_eq!(xm430_baud_code(4_500_000), Some(7));
        assert_eq!(xm430_baud_code(250_000), None);
    }

    #[test]
    fn tension_adds_current_through_the_screw_and_the_torque_constant() {
        let m = CurrentModel::default();
        assert_eq!(m.current_ma(0.0), 60.0);
        // 2 N · 2 mm / (2π · 0.9) = 7.07e-4 N·m → 0.397 mA at 1.78 N·m/A.
        let extra = m.current_ma(2.0) - 60.0;
        assert!((extra - 0.397).abs() < 0.001, "{extra}");
    }
}
