//! MCAP recordings: ros2msg message types, CDR, writer, reader and dataset builder.
