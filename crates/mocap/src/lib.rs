//! Marker frames, backbone reconstruction and contact arc length from motion capture.
//!
//! This crate turns motion-capture marker positions into the ground-truth contact location the
//! localisation labels are built on: where along the manipulator (arc length s, mm from the base)
//! the body surface meets the force-gauge probe.
//!
//! # Marker layout and naming
//!
//! Positions are in mm in the motion-capture world frame. Names are exact (a `Subject:` prefix
//! from Nexus is stripped by the CSV parser):
//!
//! | markers | where | used for |
//! |---|---|---|
//! | `base_1`, `base_2`, `base_3` | rigid triangle on the base mount, at [`RigGeometry::base_layout_mm`] in the base frame | the base frame: origin at the manipulator base centre, x along the undeformed axis, y in the bending plane, z up (normal to the bending plane) |
//! | `cm_1` .. `cm_9` | top face of the body (+z), directly above the centreline, at arc lengths [`RigGeometry::backbone_arc_mm`] (default s_i = i·170/9 mm, so `cm_9` is at the tip) and height [`RigGeometry::marker_height_mm`] above the centreline (default 7.5 + 4.7 mm) | the backbone |
//! | `mount_1`, `mount_2`, `mount_3` | rigid triangle on the gauge mount, at [`ProbeCalibration::mount_layout_mm`] in the mount frame | the probe pose |
//!
//! The probe is a circle of radius [`RigGeometry::probe_radius_mm`] (default 2 mm) in the bending
//! plane, centred at [`ProbeCalibration::probe_centre_mm`] in the mount frame. The body is a tube
//! of radius [`RigGeometry::body_radius_mm`] (7.5 mm) around the centreline. The number of
//! backbone markers follows the length of `backbone_arc_mm` (`cm_1..cm_n`).
//!
//! The defaults are the virtual rig's (crates/rig-sim): base markers at (−20, ∓25, 10) and
//! (−50, 0, 10) mm in the base frame; mount markers at (0, ∓20, 15) and (30, 0, 15) mm in a mount
//! frame whose x is the gauge axis in the compression direction (from the probe toward the
//! gauge), z normal to the bending plane, origin 40 mm behind the probe centre, so the probe
//! centre is (−40, 0, 0). A real rig measures its own and puts them in the configuration (serde:
//! JSON/TOML).
//!
//! # What happens to a frame ([`label_frame`])
//!
//! 1. **Base frame**: the three base markers are checked for rigidity against their layout
//!    (every inter-marker distance within [`Tolerances::rigid_mm`]) and fitted to it by least
//!    squares (Kabsch). All other markers are expressed in the base frame.
//! 2. **Backbone** ([`reconstruct_backbone`]): the marker height is removed along z and the
//!    centreline is fitted in the bending plane as an inextensible curve clamped at the base
//!    whose curvature is piecewise linear with nodes at 0, at the marker arc lengths and at L.
//!    The fit matches each marker at its known arc length (Levenberg–Marquardt) with a small
//!    penalty on changes of the curvature slope ([`FitOptions::smoothing_mm2`]). The length is
//!    exactly L by construction. This represents the shapes the rig makes — curvature falling
//!    linearly toward the base proximal to a point contact and constant distal to it.
//!    **Occlusion**: a missing (occluded, absent or NaN) backbone marker is left out of the fit
//!    and flagged ([`Flag::BackboneMarkerMissing`], plus [`Flag::NonFiniteMarker`] for NaN);
//!    the smoothness term bridges the gap (and beyond a missing tip marker continues the
//!    curvature slope). A contact more than [`Tolerances::max_extrapolation_mm`] (one marker
//!    spacing, 18.9 mm) beyond
//!    the last visible marker is flagged invalid ([`Flag::ContactBeyondMarkers`]). With fewer than
//!    [`Tolerances::min_backbone_markers`] (default 7 of 9, i.e. up to two occluded) the frame
//!    is refused with [`MocapError::TooFewBackboneMarkers`].
//! 3. **Probe** ([`probe_in_base`]): the mount markers are checked for rigidity against the
//!    calibrated layout and fitted to it; the probe centre follows from the calibrated offset.
//! 4. **Contact** ([`locate_contact`]): the contact arc length is the centreline point closest
//!    (in the bending plane) to the probe centre — where a frictionless contact between the tube
//!    and the circle sits.
//!
//! # The residual
//!
//! [`Contact::gap_mm`] is the in-plane distance from the centreline to the probe centre minus
//! (r + r_p): the gap between body surface and probe circle. During contact it should be about 0
//! (with 0.1 mm marker noise, within ±0.4 mm); a positive value is a gap (no contact yet,
//! or the offset is wrong), a negative one an overlap (the offset or radii are wrong). Beyond
//! ±[`Tolerances::contact_gap_mm`] the label is invalid. Whether the body is *in contact* is
//! the force gauge's call (the paper's contact label is F > 0.01 N); markers give *where*: a
//! frame just before contact with a gap under the tolerance still gets a location. The backbone
//! fit has its own residuals:
//! [`FrameLabel::backbone_rms_mm`] (in-plane marker misfit) and
//! [`FrameLabel::out_of_plane_rms_mm`].
//!
//! # What is flagged, what is refused
//!
//! Refused with a typed [`MocapError`]: a missing or NaN base or mount marker
//! ([`MocapError::MissingMarker`], [`MocapError::NonFinitePosition`]), duplicate names, a base
//! or mount triangle that is not rigid ([`MocapError::NonRigid`]: which pair, expected and
//! measured distance) or degenerate, too few backbone markers, a fit that does not converge.
//! Flagged on the [`FrameLabel`] (see [`Flag`] and [`Flag::severity`]): occluded or NaN
//! backbone markers (warning); poor backbone fit, out-of-plane backbone, probe far from the body
//! ([`Flag::ProbeFar`]) or overlapping it, probe out of the bending plane, contact beyond the
//! last visible marker, closest point at the base or tip (all invalidating: [`FrameLabel::location_mm`] is then `None`). A label is never
//! silently wrong: check `location_mm()`, or read `flags`.
//!
//! # Calibrating the probe offset
//!
//! See [`calibrate`]. The calibration is the mount-marker layout plus the probe-circle centre,
//! both in one frame attached to the mount:
//! - **configured**: measure both on the mount (CAD, calipers) and fill [`ProbeCalibration`];
//! - **pointer touch** (recommended): take the layout from any frame with
//!   [`mount_layout_from_frame`], record a second or two with a tracked pointer marker (or a
//!   temporary marker) held on the probe axis at a known height above the bending plane, and
//!   call [`calibrate_probe_from_pointer`]; it returns the mean centre and the scatter of the
//!   per-frame estimates (the residual), refusing a scatter above your limit;
//! - **touch at a known arc length**: one frame with the body touching the probe at a marked
//!   arc length on a known side, [`calibrate_probe_at_arc`].
//!
//! # Static setup
//!
//! The base mount and the gauge jig do not move during a run. [`estimate_static_setup`]
//! averages their markers over the run's frames (checking that they stayed put:
//! [`MocapError::SetupMoved`]), and [`label_frame_static`] labels each frame against the
//! averaged poses. This removes most of the per-frame pose noise (see the figures below).
//!
//! # Relabelling
//!
//! To relabel a recording with another calibration, call [`relabel`] (per-frame poses) or
//! [`relabel_static`] (one run, averaged poses) with the frames, a [`LabelConfig`] and the new
//! [`ProbeCalibration`]: plain inputs, one result per frame, in order.
//!
//! # Accuracy
//!
//! Measured by `cargo test -p mocap --test accuracy` against a generator of physically shaped
//! runs (`tests/common/mod.rs`: 16 test ids, 8 jig locations 15–145 mm on both sides, onset to
//! 0.1 N, curvature constant distal to the contact and falling linearly proximal to it, the
//! probe circle touching the body surface, 0.1 mm Gaussian noise per coordinate on every
//! marker, world frame rotated and shifted, default layouts): contact arc length error
//! 0.19 mm RMS, 0.67 mm worst over 528 frames with all markers; 0.20 mm RMS, 0.74 mm worst with
//! any one backbone marker occluded (720 frames); 0.19 mm RMS, 0.65 mm worst with two adjacent
//! markers occluded (with `cm_8` and `cm_9` both gone, contacts more than one marker spacing
//! beyond `cm_7` are flagged instead); 0.07 mm RMS, 0.20 mm worst against a static setup.
//! Against the virtual rig's own truth (`tests/rig_sim.rs`, crates/rig-sim, 16 test ids,
//! repetition 1, 0.1 mm marker noise): every contact frame (1914, measured once with the test's
//! frame stride set to 1) 0.20 mm RMS, 0.77 mm worst; 0.21 mm RMS with one backbone marker
//! occluded; 0.08 mm RMS with a static setup. The test itself takes every 4th frame (485).
//! Most of the per-frame error is the gauge-mount pose: the probe centre sits ~50 mm from the
//! mount markers, so their noise moves it along the body.
//!
//! # For simulators
//!
//! [`synthesize_markers`] places noise-free markers for a known centreline and mount pose by
//! the layout rules above, and [`mount_pose_for_probe`] builds the default mount's pose from a
//! probe centre and gauge direction.
//!
//! # Inputs
//!
//! [`MarkerFrame`]s from the virtual rig's marker stream, or Vicon Nexus Trajectories CSV
//! through [`parse_nexus_csv`] (columns documented in [`vicon_csv`]); [`write_nexus_csv`] writes
//! the same format from frames.

pub mod accuracy;
pub mod backbone;
pub mod calibrate;
pub mod config;
pub mod curve;
pub mod error;
pub mod flag;
pub mod frame;
pub mod label;
mod lm;
pub mod rigid;
pub mod setup;
pub mod synth;
pub mod vicon_csv;

/// `a <= b`, false when either is NaN (so a NaN measurement never passes a tolerance check).
pub(crate) fn at_most(a: f64, b: f64) -> bool {
    a <= b
}

pub use accuracy::{AccuracySummary, compare_locations};
pub use backbone::{BackboneFit, base_pose, reconstruct_backbone, reconstruct_backbone_with_base};
pub use calibrate::{
    PointerCalibration, ProbeSide, calibrate_probe_at_arc, calibrate_probe_from_pointer,
    mount_layout_from_frame,
};
pub use config::{FitOptions, LabelConfig, ProbeCalibration, RigGeometry, Tolerances};
pub use curve::{CurvatureProfile, PlanarCurve};
pub use error::{MocapError, RigidBody};
pub use flag::{Flag, Severity};
pub use frame::{BASE_MARKERS, MOUNT_MARKERS, Marker, MarkerFrame, backbone_marker_name};
pub use label::{
    Contact, FrameLabel, ProbeEstimate, label_frame, label_frame_with_backbone, locate_contact,
    probe_in_base, relabel,
};
pub use rigid::Pose;
pub use setup::{StaticSetup, estimate_static_setup, label_frame_static, relabel_static};
pub use synth::{mount_pose_for_probe, synthesize_markers};
pub use vicon_csv::{NexusTrajectories, parse_nexus_csv, write_nexus_csv};
