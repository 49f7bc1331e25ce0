//! Where each estimate of `infer` goes after its JSON line: the shape from the frame's strain
//! (published on the ROS 2 graph with `--ros2-streams`), the live view, and the MCAP writer
//! thread (encoding and compression happen there, not in the estimate loop).

use std::path::PathBuf;
use std::sync::Arc;

use clf_infer::Estimate;
use live::LiveServer;
use odisi::{Metadata, Received};

use super::summary::Summary;
use super::truth::FrameTruth;
use crate::messages;
use crate::writer::{WriterHandle, WriterThread};

/// The sinks after stdout, and what they need to remember between frames.
pub(super) struct Sinks {
    /// `--mcap`: the writer's queue, its thread and the file.
    pub(super) writer: Option<(WriterHandle, WriterThread, PathBuf)>,
    /// `--live`: the Foxglove WebSocket server.
    pub(super) live: Option<LiveServer>,
    /// `--ros2 --ros2-streams`: the shape goes on the graph as /clf/shape.
    ros2: Option<crate::ros2::Ros2Handle>,
    /// Reconstruct the shape from strain (for the live view, the file, ROS 2 or the truth's
    /// tip).
    want_shape: bool,
    shapes: crate::live_view::ShapeStream,
    /// The metadata last handed to the writer (it is logged when it changes).
    md_logged: Option<Arc<Metadata>>,
}

impl Sinks {
    pub(super) fn new(
        writer: Option<(WriterHandle, WriterThread, PathBuf)>,
        live: Option<LiveServer>,
        ros2: Option<crate::ros2::Ros2Handle>,
        want_shape: bool,
    ) -> Self {
        let ros2 = ros2.filter(|r| r.publishes(recording::Topic::Shape));
        Self {
            writer,
            live,
            want_shape: want_shape || ros2.is_some(),
            ros2,
            shapes: crate::live_view::ShapeStream::new(),
            md_logged: None,
        }
    }

    /// Hand one estimate and its frame to every sink (none of them blocks).
    pub(super) fn frame(
        &mut self,
        s: &mut Summary,
        frame: &Received,
        last_md: Option<&Arc<Metadata>>,
        (est, made_ns, motor_mm): (&Estimate, u64, Option<f64>),
        frame_truth: Option<&FrameTruth>,
    ) {
        let m = &frame.measurement;
        let now = odisi::system_now_ns();
        let strain_msg = (self.writer.is_some() || self.live.is_some())
            .then(|| messages::strain_frame(frame, last_md.map(Arc::as_ref)));
        let contact_at = est
            .contact
            .then(|| est.refined_location_mm.or(est.location_mm))
            .flatten();
        let shape = self.want_shape.then(|| {
            // Gauge positions from the metadata when the frame has them (a pitch), else the
            // defaults of the shape parameters.
            let (pitch, first) = messages::gauge_layout(last_md.map(Arc::as_ref), m.channel);
            self.shapes.frame(&crate::live_view::ShapeFrame {
                strain_ue: &m.data,
                first_gauge_mm: first,
                pitch_mm: pitch,
                motor_mm,
                contact: contact_at.map(|c| (c, est.force_n.unwrap_or(f64::NAN))),
                truth_contact_mm: frame_truth.and_then(|t| t.location_mm),
                host_time_ns: now,
                frame_host_time_ns: frame.host_time_ns,
                sequence: m.sequence,
            })
        });
        match &shape {
            Some(Ok(out)) => {
                s.shapes += 1;
                if let Some((tx, ty)) = frame_truth.and_then(|t| t.tip_mm) {
                    let (x, y) = out.shape.tip();
                    s.tip_errors_mm.push((x - tx).hypot(y - ty));
                }
            }
            Some(Err(e)) => {
                s.shape_errors += 1;
                if s.shape_errors <= 3 {
                    tracing::warn!("frame {}: no shape: {e}", m.sequence);
                }
            }
            None => {}
        }
        let shape_msgs = match shape {
            Some(Ok(out)) => Some((out.message, out.scene)),
            _ => None,
        };
        if let (Some(r), Some((sm, _))) = (&self.ros2, &shape_msgs) {
            r.offer(recording::AnyMessage::Shape(sm.clone()));
        }
        if let Some(l) = &self.live {
            if let Some((sm, scene)) = &shape_msgs {
                l.offer(recording::AnyMessage::Shape(sm.clone()));
                l.offer(recording::AnyMessage::Scene(scene.clone()));
            }
            if let Some(t) = frame_truth {
                l.offer(recording::AnyMessage::ContactTruth(
                    recording::ContactTruth {
                        host_time_ns: frame.host_time_ns.saturating_sub(t.age_ns),
                        contact: t.contact,
                        location_mm: t.location_mm.unwrap_or(f64::NAN),
                        force_n: t.force_n.unwrap_or(f64::NAN),
                    },
                ));
            }
            if let Some(sm) = &strain_msg {
                l.offer(recording::AnyMessage::Strain(sm.clone()));
            }
            l.offer(recording::AnyMessage::ContactEstimate(messages::estimate(
                frame.host_time_ns,
                now,
                est,
            )));
        }
        // Queued for the writer thread: encoding and compression happen there, not here.
        if let Some((w, _, _)) = self.writer.as_ref() {
            if let Some(md) = last_md
                && !self.md_logged.as_ref().is_some_and(|l| Arc::ptr_eq(l, md))
            {
                w.odisi_metadata(now, &md.raw_json);
                self.md_logged = Some(md.clone());
            }
            if let Some(sm) = strain_msg {
                w.send(sm);
            }
            w.send(messages::estimate(frame.host_time_ns, made_ns, est));
            if let Some((sm, scene)) = shape_msgs {
                w.send(recording::AnyMessage::Shape(sm));
                w.send(recording::AnyMessage::Scene(scene));
            }
            w.poll(now);
        }
    }
}
