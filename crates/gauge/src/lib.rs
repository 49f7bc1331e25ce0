//! Omega DFG55 / Mark-10 Series 5 (GCL2) codec, driver and simulated gauge.
