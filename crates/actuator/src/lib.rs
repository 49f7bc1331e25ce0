//! Dynamixel Protocol 2.0 codec, XM430 driver and simulated servo.
