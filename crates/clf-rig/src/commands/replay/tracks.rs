//! Latest at or before: the tracks read from a recording and, from them, each strain frame's
//! label and motor input.

use clf_infer::{MotorInput, Truth};
use recording::LocationSource;

use crate::cli::{Labels, Location};

/// Latest value at or before a time in a time-sorted series ([`recording::latest_at_or_before`]).
pub(super) struct Track<T> {
    items: Vec<(u64, T)>,
    /// Index of the item the last lookup found.
    last: Option<usize>,
}

impl<T> Track<T> {
    pub(super) fn new(items: Vec<(u64, T)>) -> Self {
        Self { items, last: None }
    }

    pub(super) fn at(&mut self, t: u64) -> Option<&(u64, T)> {
        self.last = recording::latest_at_or_before(&self.items, t, |(ti, _)| *ti);
        self.last.and_then(|i| self.items.get(i))
    }
}

/// Latest raw message at or before a time, labelled by a [`LocationSource`] at most once.
pub(super) struct RawTrack {
    track: Track<Vec<u8>>,
    cache: Option<(usize, f64)>,
}

impl RawTrack {
    pub(super) fn new(items: Vec<(u64, Vec<u8>)>) -> Self {
        Self {
            track: Track::new(items),
            cache: None,
        }
    }

    /// `(message time, location mm)` of the latest message at or before `t`.
    fn at(
        &mut self,
        t: u64,
        source: &mut dyn LocationSource,
    ) -> Result<Option<(u64, f64)>, recording::CdrError> {
        let Some(&(lt, _)) = self.track.at(t) else {
            return Ok(None);
        };
        let Some(idx) = self.track.last else {
            return Ok(None);
        };
        if let Some((i, v)) = self.cache
            && i == idx
        {
            return Ok(Some((lt, v)));
        }
        let data = self
            .track
            .items
            .get(idx)
            .map(|(_, d)| d.as_slice())
            .unwrap_or_default();
        let v = source.location_mm(lt, data)?;
        self.cache = Some((idx, v));
        Ok(Some((lt, v)))
    }
}

/// One `/sim/truth` message.
#[derive(Debug, Clone, Copy)]
pub(super) struct TruthSample {
    pub(super) contact: bool,
    pub(super) force_n: f64,
    pub(super) location_mm: f64,
}

/// What a strain frame is paired with: the tracks of the recording and the label rules.
pub(super) struct FrameInputs {
    pub(super) motor: Track<f64>,
    pub(super) force: Track<f64>,
    pub(super) truth: Track<TruthSample>,
    /// The location topic's raw messages (`--labels gauge`).
    pub(super) location: RawTrack,
    pub(super) location_source: Box<dyn LocationSource>,
    pub(super) location_from: Location,
    pub(super) labels: Labels,
    pub(super) contact_threshold: f64,
    pub(super) max_label_age_ns: u64,
}

impl FrameInputs {
    /// The label of the frame at `t` (`None`: missing or too old), and the fresh truth sample
    /// at or before it (shown beside the shape with `--live`).
    pub(super) fn label(&mut self, t: u64) -> (Option<Truth>, Option<TruthSample>) {
        let max_age = self.max_label_age_ns;
        let fresh = |lt: u64| t.saturating_sub(lt) <= max_age;
        let truth_now = self
            .truth
            .at(t)
            .copied()
            .filter(|(lt, _)| fresh(*lt))
            .map(|(_, s)| s);
        let label = match self.labels {
            Labels::Gauge => {
                let force = self.force.at(t).copied().filter(|(lt, _)| fresh(*lt));
                force.map(|(_, f)| {
                    let contact = f >= self.contact_threshold;
                    let location_mm = if contact {
                        match self.location.at(t, self.location_source.as_mut()) {
                            Ok(Some((lt, v))) if fresh(lt) => v,
                            Ok(_) => f64::NAN,
                            Err(e) => {
                                tracing::warn!("{} at {t} ns: {e}", self.location_from.topic());
                                f64::NAN
                            }
                        }
                    } else {
                        f64::NAN
                    };
                    Truth {
                        contact,
                        force_n: f,
                        location_mm,
                    }
                })
            }
            Labels::Truth => truth_now.map(|s| Truth {
                contact: s.contact,
                force_n: s.force_n,
                location_mm: if s.contact { s.location_mm } else { f64::NAN },
            }),
        };
        (label, truth_now)
    }

    /// The motor input of the frame at `t`: the latest reading at most `max_age_ns` older than
    /// the frame, else `Missing` (classifier only).
    pub(super) fn motor(&mut self, t: u64, max_age_ns: u64) -> MotorInput {
        match self.motor.at(t) {
            Some(&(mt, mm)) if t.saturating_sub(mt) <= max_age_ns && mm.is_finite() => {
                MotorInput::LastKnown {
                    position_mm: mm,
                    age_ns: t.saturating_sub(mt),
                }
            }
            _ => MotorInput::Missing,
        }
    }
}
