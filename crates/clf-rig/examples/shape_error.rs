//! Tip error of the shape from strain over protocol runs on the virtual rig (batch, not real
//! time): for each test id, one repetition, every frame's reconstructed tip against the rig's
//! true tip. `cargo run --release -p clf-rig --example shape_error [SEED] [TEST...]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use clf_infer::ShapeParams;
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
    for test in tests {
        let frames = run_repetition(&mut rig, test, 1, BatchOptions::default()).unwrap();
        let mut e: Vec<f64> = frames
            .iter()
            .map(|f| {
                let c = f.truth.in_contact.then_some(f.truth.s_c_mm);
                let s = p.reconstruct(&f.strain_ue, c).unwrap();
                let (x, y) = s.tip();
                (x - f.truth.tip_x_mm).hypot(y - f.truth.tip_y_mm)
            })
            .collect();
        all.extend_from_slice(&e);
        e.sort_by(f64::total_cmp);
        let max_tip = frames
            .iter()
            .map(|f| f.truth.tip_y_mm.abs())
            .fold(0.0, f64::max);
        println!(
            "{test}: {} frames, tip |y| up to {max_tip:.1} mm; tip error mm mean {:.3}, p95 {:.3}, max {:.3}",
            e.len(),
            e.iter().sum::<f64>() / e.len() as f64,
            e[(e.len() * 95) / 100],
            e[e.len() - 1]
        );
    }
    all.sort_by(f64::total_cmp);
    println!(
        "all: {} frames; tip error mm mean {:.3}, p95 {:.3}, max {:.3}",
        all.len(),
        all.iter().sum::<f64>() / all.len() as f64,
        all[(all.len() * 95) / 100],
        all[all.len() - 1]
    );
}
