//! Dynamixel Protocol 2.0 codec, XM430 driver and simulated servo.
pub mod control_table;
pub mod driver;
pub mod profile;
pub mod protocol;
pub mod sim;
pub mod units;
