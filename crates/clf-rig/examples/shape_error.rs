//! Tip error of the shape from strain over protocol runs on the virtual rig (batch, not real
//! time): for each test id, one repetition, every frame's reconstructed tip against the rig's
//! true tip, with the strain scale measured against the tendon's travel
//! ([`clf_infer::ShapeTracker`]) and, beside it, the nominal scale alone.
//! `cargo run --release -p clf-rig --example shape_error [SEED] [TEST...]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use clf_infer::{ShapeParams, ShapeTracker, TendonKinematics};
use rig_sim::batch::{BatchOptions, run_repetition};
use rig_sim::{Rig, RigParams, TestId};

fn main() {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().map_or(1, |s| s.parse().expect("SEED"));
    let tests: Vec<TestId> = {
        let t: Vec<TestId> = args.map(|a| a.parse().expect("test id")).collect();
        if t.is_empty() { TestId::all() } else { t }
    };
    let p = ShapeParams::default();
    let mut rig = Rig::new(RigParams::default(), seed).unwrap();
    let mut all = Vec::new();
    let mut all_nominal = Vec::new();
    for test in tests {
        let frames = run_repetition(&mut rig, test, 1, BatchOptions::default()).unwrap();
        let mut tracker = ShapeTracker::new(p, Some(TendonKinematics::default())).unwrap();
        let err = |s: &clf_infer::Shape, f: &rig_sim::batch::Frame| {
            let (x, y) = s.tip();
            (x - f.truth.tip_x_mm).hypot(y - f.truth.tip_y_mm)
        };
        let mut e: Vec<f64> = frames
            .iter()
            .map(|f| {
                let c = f.truth.in_contact.then_some(f.truth.s_c_mm);
                let s = tracker.update(&f.strain_ue, Some(f.motor_mm), c).unwrap();
                all_nominal.push(err(&p.reconstruct(&f.strain_ue, c).unwrap(), f));
                err(&s, f)
            })
            .collect();
        all.extend_from_slice(&e);
        e.sort_by(f64::total_cmp);
        let max_tip = frames
            .iter()
            .map(|f| f.truth.tip_y_mm.abs())
            .fold(0.0, f64::max);
        println!(
            "{test}: {} frames, tip |y| up to {max_tip:.1} mm, scale {:.4}; tip error mm mean {:.3}, p95 {:.3}, max {:.3}",
            e.len(),
            tracker.scale(),
            e.iter().sum::<f64>() / e.len() as f64,
            e[(e.len() * 95) / 100],
            e[e.len() - 1]
        );
    }
    for (name, mut v) in [("all", all), ("all, nominal scale", all_nominal)] {
        v.sort_by(f64::total_cmp);
        println!(
            "{name}: {} frames; tip error mm mean {:.3}, p95 {:.3}, max {:.3}",
            v.len(),
            v.iter().sum::<f64>() / v.len() as f64,
            v[(v.len() * 95) / 100],
            v[v.len() - 1]
        );
    }
}
