//! Errors of the rig model.

/// Everything that can go wrong in the physics, the sensor model or the protocol runner.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SimError {
    /// A parameter is outside the range the model supports.
    #[error("parameter `{name}` = {value} is invalid: {reason}")]
    InvalidParameter {
        /// Parameter name as in [`crate::params`].
        name: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A test id that is not `cv1..cv8` or `cc1..cc8`.
    #[error("unknown test id `{0}` (expected cv1..cv8 or cc1..cc8)")]
    UnknownTestId(String),
    /// The quasi-static solver did not converge.
    #[error(
        "{stage} solve did not converge after {iterations} iterations (residual {residual:.3e}, tendon travel {travel_mm:.4} mm)"
    )]
    NoConvergence {
        /// Which problem (free bending or contact).
        stage: &'static str,
        /// Iterations spent.
        iterations: usize,
        /// Final scaled residual norm.
        residual: f64,
        /// Commanded tendon travel, mm.
        travel_mm: f64,
    },
    /// The rolling contact left the rod: over the pole of its rounded tip (surface coordinate
    /// `L + r·π/2`, see `rod::ContactSolution::surface`). The tip passes the probe; the model
    /// does not follow a rod hooked behind it.
    #[error(
        "the contact slid off the rod over its tip at tendon travel {travel_mm:.4} mm (surface coordinate {s_c_mm:.3} mm, rod length {length_mm} mm): the probe is at the end of the rod's reach"
    )]
    ContactOffRod {
        /// Contact surface coordinate reached, mm.
        s_c_mm: f64,
        /// Rod length, mm.
        length_mm: f64,
        /// Commanded tendon travel, mm.
        travel_mm: f64,
    },
    /// The physics failed during a protocol run: which run, where the tendon was, and why.
    #[error("test {test_id} repetition {repetition}: {source}")]
    InRun {
        /// Test id.
        test_id: String,
        /// Repetition.
        repetition: u32,
        /// The failure.
        source: Box<SimError>,
    },
    /// A protocol run did not reach the stop force within the travel limit.
    #[error(
        "test {test_id} repetition {repetition}: force never reached {stop_force_n} N within {max_travel_mm} mm of tendon travel (peak {peak_force_n:.4} N)"
    )]
    StopForceNotReached {
        /// Test id.
        test_id: String,
        /// Repetition.
        repetition: u32,
        /// Stop threshold, N.
        stop_force_n: f64,
        /// Travel limit, mm.
        max_travel_mm: f64,
        /// Largest gauge reading seen, N.
        peak_force_n: f64,
    },
    /// The protocol runner ended a batch run with an interlock (other than a missing contact).
    #[error("test {test_id} repetition {repetition}: the protocol stopped: {reason}")]
    ProtocolAborted {
        /// Test id.
        test_id: String,
        /// Repetition.
        repetition: u32,
        /// The interlock, as the runner states it.
        reason: String,
    },
}
