//! Omega DFG55 / Mark-10 Series 5 (GCL2) codec, driver and simulated gauge.

pub mod clock;
pub mod codec;
pub mod driver;
pub mod error;
pub mod sim;
pub mod units;

pub use clock::{Clock, SystemClock, TokioClock};
pub use codec::{Command, GaugeErrorCode, GaugeSign, LineDecoder, Polarity, PushLoads};
pub use driver::{
    DriverConfig, ForceReading, Gauge, GaugeHandle, GaugeInfo, Health, HealthState, PollRate,
    open_serial,
};
pub use error::{CommandError, DriverError, FrameError, ReplyError};
pub use sim::{ForceSource, SimConfig, SimHandle, Simulator};
pub use units::{Decimal, Unit};
