//! Marker frames, backbone reconstruction and contact arc length from motion capture.
