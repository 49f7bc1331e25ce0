//! Strain profiles and rod shapes as the contact force grows, for the documentation figure.
//!
//! `cargo run -p rig-sim --release --example figure_data -- cv6 cc6 > profiles.json`
//!
//! For each test id: one approach with every nuisance at its default, recording the clean
//! strain (no ODiSI noise), one noisy frame, the shape and the probe at gauge-force levels
//! 0 (just before contact), 0.02, 0.04, 0.06, 0.08 and 0.10 N (true force along the gauge axis).
use rig_sim::{Rig, RigParams, TestId};
use serde_json::json;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let tests: Vec<TestId> = std::env::args()
        .skip(1)
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    let mut out = Vec::new();
    for test in tests {
        let mut rig = Rig::new(RigParams::default(), 1)?;
        rig.set_test(Some(test))?;
        rig.start_run(1)?;
        let levels = [0.02, 0.04, 0.06, 0.08, 0.10];
        let mut next = 0;
        let mut travel = 0.0;
        let mut records = Vec::new();
        let mut before = None;
        let (mut clean, mut noisy, mut quality) = (Vec::new(), Vec::new(), Vec::new());
        while next < levels.len() && travel < 30.0 {
            travel += 0.01;
            rig.step(0.0125, travel)?;
            let f = rig.truth().axial_force_n;
            let record = |rig: &mut Rig,
                          clean: &mut Vec<f64>,
                          noisy: &mut Vec<f64>,
                          quality: &mut Vec<f32>| {
                rig.clean_strain(clean);
                rig.measured_strain(noisy, quality);
                let eq = rig.equilibrium();
                json!({
                    "force_n": rig.truth().axial_force_n,
                    "s_c_mm": rig.truth().s_c_mm,
                    "travel_mm": rig.travel_mm(),
                    "strain_ue": clean,
                    "noisy_ue": noisy.iter().map(|v| if v.is_finite() { Some(*v) } else { None }).collect::<Vec<_>>(),
                    "x_mm": eq.shape.x.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
                    "y_mm": eq.shape.y.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
                })
            };
            if f <= 0.0 {
                before = Some(record(&mut rig, &mut clean, &mut noisy, &mut quality));
            } else if f >= levels[next] {
                if records.is_empty()
                    && let Some(b) = before.take()
                {
                    records.push(b);
                }
                records.push(record(&mut rig, &mut clean, &mut noisy, &mut quality));
                next += 1;
            }
        }
        let p = rig.placement().ok_or("no placement")?;
        out.push(json!({
            "test_id": test.to_string(),
            "gauge_centres_mm": rig.layout().centres_mm,
            "probe_centre_mm": p.centre_mm,
            "probe_radius_mm": rig.params().probe.radius_mm,
            "body_radius_mm": rig.params().rod.radius_mm,
            "design_s_mm": p.design_s_mm,
            "records": records,
        }));
    }
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
