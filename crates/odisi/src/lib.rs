//! OMSP (ODiSI Measurement Streaming Protocol): sans-IO codec, async client and simulated interrogator.
