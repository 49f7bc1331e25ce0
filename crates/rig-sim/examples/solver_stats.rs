//! Print how many rod integrations the solver spends per step along a protocol-like ramp.
//!
//! `cargo run -p rig-sim --release --example solver_stats -- [test id] [step mm]`
use rig_sim::{Rig, RigParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let test = args.next().unwrap_or_else(|| "cv6".to_owned());
    let step: f64 = args.next().map_or(Ok(0.04), |s| s.parse())?;
    let mut rig = Rig::new(RigParams::default(), 1)?;
    rig.set_test(Some(test.parse()?))?;
    rig.start_run(1)?;
    let (mut travel, mut n, mut evals_free, mut n_free, mut evals_contact, mut n_contact) =
        (0.0, 0, 0, 0, 0, 0);
    let t0 = std::time::Instant::now();
    while rig.truth().axial_force_n < 0.12 {
        travel += step;
        let eq = rig.step(step / 0.8, travel)?;
        n += 1;
        if eq.contact.is_some() {
            evals_contact += eq.evaluations;
            n_contact += 1;
        } else {
            evals_free += eq.evaluations;
            n_free += 1;
        }
    }
    let el = t0.elapsed();
    println!(
        "{n} steps in {el:?} ({:?}/step); free {n_free} steps, {:.2} evals/step; contact {n_contact} steps, {:.2} evals/step",
        el / n,
        evals_free as f64 / n_free.max(1) as f64,
        evals_contact as f64 / n_contact.max(1) as f64
    );
    Ok(())
}
