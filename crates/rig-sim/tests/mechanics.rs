//! Physics checks of the rod solver (issue list): constant-curvature arc, small-deflection
//! point load, linearised force growth, moment balance at every solve, strain kink at contact,
//! strong notch contrast.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_sim::geometry::{Placement, Side, TestId};
use rig_sim::params::{RigParams, RodParams};
use rig_sim::rod::{Actuation, Load, PointLoad, Rod, SolverState, solve};
use rig_sim::{Rig, SimError};

const D: f64 = 5.5e-3;

fn uniform_rod_params() -> RodParams {
    RodParams {
        notch_width_mm: 0.0,
        ..RodParams::default()
    }
}

fn act(sign: f64, travel_m: f64) -> Actuation {
    Actuation {
        sign,
        offset: D,
        travel: travel_m,
        tendon_stiffness: f64::INFINITY,
        capstan: 0.0,
        contact_friction: 0.0,
        slip: None,
    }
}

#[test]
fn pure_tendon_moment_on_uniform_rod_is_a_circular_arc() {
    let rod = Rod::new(&uniform_rod_params(), 1.0, 0.0).unwrap();
    for (sign, travel_mm) in [(1.0, 2.0), (1.0, 6.0), (-1.0, 9.0), (1.0, 14.0)] {
        let mut st = SolverState::default();
        let eq = solve(&rod, &act(sign, travel_mm * 1e-3), None, &[], &mut st).unwrap();
        let theta = sign * travel_mm * 1e-3 / D;
        let l = rod.length();
        let k = theta / l;
        let expected = [(k * l).sin() / k, (1.0 - (k * l).cos()) / k];
        let tip = [*eq.shape.x.last().unwrap(), *eq.shape.y.last().unwrap()];
        let err = (tip[0] - expected[0]).hypot(tip[1] - expected[1]) / l;
        assert!(
            err < 1e-6,
            "travel {travel_mm} mm: tip error {err:e} relative"
        );
        assert!((eq.theta_tip - theta).abs() < 1e-10);
        // Tension from T·d = EI·κ.
        let t = 1e-3 * k.abs() / D;
        assert!(
            (eq.tension_base - t).abs() < 1e-9 * t,
            "tension {} vs {t}",
            eq.tension_base
        );
        assert!(eq.contact.is_none());
    }
}

#[test]
fn pure_moment_on_notched_rod_gives_exact_cell_curvatures() {
    for ratio in [0.3, 0.05] {
        let p = RodParams {
            notch_ratio: ratio,
            ..RodParams::default()
        };
        let rod = Rod::new(&p, 1.0, 0.0).unwrap();
        let mut st = SolverState::default();
        let eq = solve(&rod, &act(1.0, 7e-3), None, &[], &mut st).unwrap();
        let m = D * eq.tension_base;
        for (dth, c) in eq.shape.dtheta.iter().zip(rod.compliance()) {
            assert!((dth - m * c).abs() < 1e-14, "cell curvature off");
        }
        assert!((eq.theta_tip - 7e-3 / D).abs() < 1e-12);
        // Harmonic mean: the total compliance equals L/EI_eff.
        let expected = rod.length() / p.ei_eff_nm2;
        assert!(
            (rod.total_compliance() - expected).abs() < 1e-9 * expected,
            "ratio {ratio}"
        );
        // Notch curvature exceeds ligament curvature by the stiffness contrast.
        let (lo, hi) = rod
            .compliance()
            .iter()
            .fold((f64::MAX, 0.0_f64), |(a, b), &c| (a.min(c), b.max(c)));
        assert!(hi / lo > 1.0 / (ratio + 0.1), "contrast {}", hi / lo);
    }
}

/// Point force at s = a on a straight cantilever (no tendon), fixed point on where the force
/// acts; compare with linear beam theory.
#[test]
fn small_deflection_point_load_matches_linear_beam() {
    let rod = Rod::new(&uniform_rod_params(), 1.0, 0.0).unwrap();
    let ei = 1e-3;
    let l = rod.length();
    for a in [0.03, 0.085, 0.16] {
        let f = 1e-4; // N: deflection ~ 0.1 mm
        let mut p_c = [a, 0.0];
        let mut shape = rig_sim::rod::Shape::default();
        for _ in 0..5 {
            let load = Load {
                sign: 1.0,
                offset: D,
                tension_base: 0.0,
                capstan: 0.0,
                contact: Some(PointLoad {
                    s_c: a,
                    p_c,
                    force: [0.0, -f],
                }),
            };
            let end = rod.integrate(&load, &[], Some(&mut shape));
            p_c = end.p_c;
        }
        let tip_defl = *shape.y.last().unwrap();
        let expected = -f * a * a * (3.0 * l - a) / (6.0 * ei);
        assert!(
            ((tip_defl - expected) / expected).abs() < 0.01,
            "a = {a}: tip {tip_defl:e} vs {expected:e}"
        );
        let h = rod.cell_length();
        for (j, dth) in shape.dtheta.iter().enumerate() {
            let s = (j as f64 + 0.5) * h;
            if s < a - h {
                let k = -f * (a - s) / ei;
                assert!(
                    ((dth / h - k) / k).abs() < 0.01,
                    "a = {a}, s = {s}: curvature {} vs {k}",
                    dth / h
                );
            } else if s > a + h {
                assert!(dth.abs() < 1e-15, "curvature beyond the load point");
            }
        }
    }
}

fn placed_obstacle(rod: &Rod, side: Side, s_mm: f64, onset_deg: f64) -> rig_sim::rod::Obstacle {
    let reach = 9.5e-3;
    Placement::on_free_shape(rod, side, D, s_mm, onset_deg.to_radians(), reach, 0.0)
        .obstacle(reach, 0.0)
}

/// dF/dΔl = 3·EI / (2·d·s_c·(L − 0.75·s_c)) for small deflection (physics.md 2.7).
#[test]
fn force_growth_follows_the_linearised_slope_for_small_travel() {
    let rod = Rod::new(&uniform_rod_params(), 1.0, 0.0).unwrap();
    let l = rod.length();
    for s_k in [30.0, 120.0, 160.0] {
        let onset_deg = 3.0;
        let obs = placed_obstacle(&rod, Side::Convex, s_k, onset_deg);
        let onset_travel = onset_deg.to_radians() * D;
        let mut st = SolverState::default();
        let mut samples = Vec::new();
        for k in 0..=20 {
            let travel = onset_travel + 2e-6 + k as f64 * 5e-6;
            let eq = solve(&rod, &act(1.0, travel), Some(&obs), &[], &mut st).unwrap();
            let c = eq.contact.expect("in contact after onset");
            samples.push((travel, c.normal_force, c.s_c));
        }
        let (t0, f0, _) = samples[0];
        let (t1, f1, s1) = *samples.last().unwrap();
        let slope = (f1 - f0) / (t1 - t0);
        let s_c = s1;
        let expected = 3.0 * 1e-3 / (2.0 * D * s_c * (l - 0.75 * s_c));
        let rel = (slope - expected) / expected;
        assert!(
            rel.abs() < 0.03,
            "s_k {s_k}: slope {slope:.2} N/m vs linearised {expected:.2} N/m ({rel:+.3})"
        );
    }
}

/// Large-deflection reference from physics.md 2.7 (EI 1e-3, d 5.5 mm, s_k 120 mm, onset at
/// a 54.3° tip angle): at a 93.0° tip angle F ≈ 0.131 N, T ≈ 2.688 N, s_c ≈ 125.0 mm.
#[test]
fn large_deflection_contact_matches_the_reference_solution() {
    let rod = Rod::new(&uniform_rod_params(), 1.0, 0.0).unwrap();
    let obs = placed_obstacle(&rod, Side::Convex, 120.0, 54.3);
    let mut st = SolverState::default();
    let target = 93.0_f64.to_radians() * D;
    let mut travel = 54.3_f64.to_radians() * D;
    let mut last = None;
    while travel < target {
        travel = (travel + 0.1e-3).min(target);
        last = Some(solve(&rod, &act(1.0, travel), Some(&obs), &[], &mut st).unwrap());
    }
    let eq = last.unwrap();
    let c = eq.contact.unwrap();
    assert!(
        (c.normal_force - 0.131).abs() < 0.131 * 0.03,
        "F {}",
        c.normal_force
    );
    assert!(
        (eq.tension_base - 2.688).abs() < 2.688 * 0.02,
        "T {}",
        eq.tension_base
    );
    assert!((c.s_c * 1e3 - 125.0).abs() < 0.5, "s_c {}", c.s_c * 1e3);
    assert!(eq.moment_balance_error(&rod) < 1e-4);
}

fn ramp_and_check(params: RigParams, test: &str, seed: u64) -> (usize, f64) {
    let mut rig = Rig::new(params, seed).unwrap();
    rig.set_test(Some(test.parse().unwrap())).unwrap();
    rig.start_run(1).unwrap();
    let mut contact_steps = 0;
    let mut worst: f64 = 0.0;
    let mut peak: f64 = 0.0;
    let mut travel = 0.0;
    // Pull to well past onset, then return: 20 Hz steps at 0.8 mm/s.
    let mut step = |rig: &mut Rig, travel: f64| -> f64 {
        let eq = rig.step(0.05, travel).unwrap().clone();
        worst = worst.max(eq.moment_balance_error(rig.rod()));
        eq.contact.map_or(0.0, |c| {
            contact_steps += 1;
            c.axial_force
        })
    };
    while peak < 0.12 && travel < 20.0 {
        travel += 0.04;
        peak = peak.max(step(&mut rig, travel));
    }
    while travel > 0.0 {
        travel = (travel - 0.04_f64).max(0.0);
        step(&mut rig, travel);
    }
    assert!(worst < 1e-4, "{test}: moment balance error {worst:e}");
    (contact_steps, worst)
}

#[test]
fn moment_balance_holds_at_every_solve_with_all_nuisances() {
    for test in ["cv1", "cv5", "cv8", "cc2", "cc7"] {
        let (steps, _) = ramp_and_check(RigParams::default(), test, 7);
        assert!(steps > 20, "{test}: only {steps} steps in contact");
    }
}

#[test]
fn strong_notch_contrast_and_probe_friction_solve_cleanly() {
    let mut p = RigParams::default();
    p.rod.notch_ratio = 0.05;
    for test in ["cv3", "cc6"] {
        let (steps, _) = ramp_and_check(p.clone(), test, 3);
        assert!(steps > 20);
    }
    p.probe.friction = 0.6;
    let (steps, _) = ramp_and_check(p, "cv6", 3);
    assert!(steps > 20);
}

/// Refining the grid changes the contact solution less and less (second order), also with a
/// strong contrast (ratio 0.05).
#[test]
fn strong_contrast_contact_converges_under_grid_refinement() {
    let mut results = Vec::new();
    for cells in [170, 340, 680, 1360] {
        let p = RodParams {
            notch_ratio: 0.05,
            cells,
            ..RodParams::default()
        };
        let rod = Rod::new(&p, 1.0, 0.0).unwrap();
        let obs = placed_obstacle(&rod_for_placement(), Side::Convex, 100.0, 50.0);
        let mut st = SolverState::default();
        let mut eq = None;
        let mut travel = 4.0e-3;
        while travel < 8.5e-3 {
            eq = Some(solve(&rod, &act(1.0, travel), Some(&obs), &[], &mut st).unwrap());
            travel += 0.25e-3;
        }
        let c = eq.unwrap().contact.unwrap();
        results.push((c.normal_force, c.s_c));
    }
    let d1 = (results[1].0 - results[0].0).abs();
    let d2 = (results[2].0 - results[1].0).abs();
    let d3 = (results[3].0 - results[2].0).abs();
    assert!(d2 < d1 && d3 < d2, "force differences {d1:e} {d2:e} {d3:e}");
    assert!(
        d3 / results[3].0 < 1e-3,
        "finest grids differ by {}",
        d3 / results[3].0
    );
}

fn rod_for_placement() -> Rod {
    Rod::new(
        &RodParams {
            notch_ratio: 0.05,
            ..RodParams::default()
        },
        1.0,
        0.0,
    )
    .unwrap()
}

#[test]
fn strain_has_a_kink_at_contact_and_free_curvature_distal() {
    let p = RigParams::ideal();
    let mut rig = Rig::new(p.clone(), 1).unwrap();
    let test: TestId = "cv6".parse().unwrap();
    rig.set_test(Some(test)).unwrap();
    rig.start_run(1).unwrap();
    let mut travel = 0.0;
    while rig.truth().axial_force_n < 0.08 {
        travel += 0.05;
        rig.step(0.05, travel).unwrap();
    }
    let truth = rig.truth();
    let mut strain = Vec::new();
    rig.clean_strain(&mut strain);
    let centres = rig.layout().centres_mm.clone();
    // Free curvature distal to the contact: δ·d·T/EI (ripple off, no friction).
    let free = p.fiber.delta_mm * 1e-3 * D * truth.tension_n / p.rod.ei_eff_nm2 * 1e6;
    let mut distal = 0;
    for (s, e) in centres.iter().zip(&strain) {
        if *s > truth.s_c_mm + 1.5 && *s < 168.0 {
            assert!((e - free).abs() < 1e-3 * free, "s {s}: {e} vs free {free}");
            distal += 1;
        }
    }
    assert!(distal > 20);
    // Proximal: strain falls with the lever arm, a clear slope; fit lines on both sides and
    // intersect them: the kink sits at s_c.
    let fit = |lo: f64, hi: f64| {
        let pts: Vec<(f64, f64)> = centres
            .iter()
            .zip(&strain)
            .filter(|(s, _)| **s > lo && **s < hi)
            .map(|(s, e)| (*s, *e))
            .collect();
        let n = pts.len() as f64;
        let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let (mx, my) = (sx / n, sy / n);
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let slope = sxy / sxx;
        (slope, my - slope * mx)
    };
    let (k1, b1) = fit(truth.s_c_mm - 12.0, truth.s_c_mm - 1.0);
    let (k2, b2) = fit(truth.s_c_mm + 1.0, truth.s_c_mm + 12.0);
    assert!(k1 > 5.0, "proximal slope {k1} µε/mm");
    assert!(k2.abs() < 1e-3 * k1, "distal slope {k2}");
    let kink = (b2 - b1) / (k1 - k2);
    assert!(
        (kink - truth.s_c_mm).abs() < 0.5,
        "kink at {kink} mm, contact at {} mm",
        truth.s_c_mm
    );
}

#[test]
fn concave_tests_read_compressive_and_convex_tensile() {
    let mut rig = Rig::new(RigParams::ideal(), 1).unwrap();
    for (test, sign) in [("cv4", 1.0), ("cc4", -1.0)] {
        rig.set_test(Some(test.parse().unwrap())).unwrap();
        rig.start_run(1).unwrap();
        rig.step(0.05, 3.0).unwrap();
        let mut e = Vec::new();
        rig.clean_strain(&mut e);
        assert!(e[50] * sign > 200.0, "{test}: {}", e[50]);
    }
}

#[test]
fn bad_parameters_are_rejected_with_their_name() {
    let mut p = RigParams::default();
    p.rod.notch_width_mm = 6.0;
    assert!(matches!(
        p.validate(),
        Err(SimError::InvalidParameter {
            name: "rod.notch_width_mm",
            ..
        })
    ));
    let mut p = RigParams::default();
    p.probe.jig_locations_mm[7] = 175.0;
    assert!(matches!(
        Rig::new(p, 1),
        Err(SimError::InvalidParameter {
            name: "probe.jig_locations_mm",
            ..
        })
    ));
    let mut p = RigParams::default();
    p.tendon.stiffness_n_per_mm = f64::NAN;
    assert!(p.validate().is_err());
    let mut p = RigParams::default();
    p.fiber.sign = 0.5;
    let err = p.validate().unwrap_err();
    assert_eq!(
        err.to_string(),
        "parameter `fiber.sign` = 0.5 is invalid: must be +1 or -1"
    );
    assert!(Rod::new(&RodParams::default(), -1.0, 0.0).is_err());
}

#[test]
fn bad_contact_strain_parameters_are_rejected_with_their_name() {
    type Set = fn(&mut RigParams);
    let cases: [(Set, &str); 5] = [
        (|p| p.fiber.contact_share = -0.1, "fiber.contact_share"),
        (
            |p| p.fiber.contact_length_mm = 0.0,
            "fiber.contact_length_mm",
        ),
        (
            |p| p.fiber.imprint_ue_per_n = f64::NAN,
            "fiber.imprint_ue_per_n",
        ),
        (
            |p| p.fiber.imprint_sigma_mm = -1.5,
            "fiber.imprint_sigma_mm",
        ),
        (|p| p.spread.takeup_mm = f64::NAN, "spread.takeup_mm"),
    ];
    for (set, want) in cases {
        let mut p = RigParams::default();
        set(&mut p);
        match p.validate() {
            Err(SimError::InvalidParameter { name, .. }) => assert_eq!(name, want),
            other => panic!("{want}: {other:?}"),
        }
    }
}

/// Tendon travel at which contact begins, found by pulling in 0.01 mm steps.
fn onset_travel_mm(rig: &mut Rig) -> f64 {
    let mut travel = 0.0;
    while travel < 20.0 {
        travel += 0.01;
        if rig.step(0.0125, travel).unwrap().contact.is_some() {
            return travel;
        }
    }
    panic!("no contact within 20 mm of travel");
}

#[test]
fn tendon_takeup_moves_the_onset_per_run_but_not_the_bend() {
    let mut params = RigParams::ideal();
    params.spread.enabled = true;
    params.spread.ei_rel = 0.0;
    params.spread.d_rel = 0.0;
    params.spread.delta_rel = 0.0;
    params.spread.takeup_mm = 0.5;
    let mut rig = Rig::new(params, 3).unwrap();
    rig.set_test(Some("cv4".parse().unwrap())).unwrap();
    let mut onsets = Vec::new();
    let mut tip_angles = Vec::new();
    for rep in 1..=4 {
        rig.start_run(rep).unwrap();
        // The take-up is slack travel: the rod stays straight at first.
        assert!(rig.step(0.0125, 0.005).unwrap().tension_base.abs() < 1e-9);
        onsets.push(onset_travel_mm(&mut rig));
        tip_angles.push(*rig.equilibrium().shape.theta.last().unwrap());
    }
    let spread = onsets.iter().cloned().fold(f64::MIN, f64::max)
        - onsets.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.05, "onsets {onsets:?} hardly differ");
    // Contact happens at the same bend: the obstacle did not move, only the slack did.
    for a in &tip_angles {
        assert!(
            (a - tip_angles[0]).abs() < 0.01,
            "tip angles at onset {tip_angles:?}"
        );
    }
}

/// The study's `probe` family (clf_rig.study.FAMILIES): a larger probe, a contact angle and
/// Coulomb friction at the probe.
fn probe_family() -> RigParams {
    let mut p = RigParams::default();
    p.probe.radius_mm = 3.5;
    p.probe.contact_angle_deg = 20.0;
    p.probe.friction = 0.3;
    p
}

/// Equilibrium of one contact step, checked from the solution itself: moment balance along
/// the rod, the contact point at the probe's reach from its centre, the contact normal
/// perpendicular to the rod's side (or turned by σ − L over r on the rounded tip), and the
/// friction inside Coulomb's cone. `balance` bounds the relative moment-balance error. Returns
/// the contact's surface coordinate and friction.
fn check_contact_equilibrium(rig: &Rig, mu: f64, balance: f64) -> Option<(f64, f64)> {
    let eq = rig.equilibrium();
    let c = eq.contact?;
    let rod = rig.rod();
    let p = rig.params();
    let mb = eq.moment_balance_error(rod);
    assert!(mb < balance, "moment balance {mb:e} at σ {} m", c.surface);
    let reach = (p.rod.radius_mm + p.probe.radius_mm) * 1e-3;
    let n = [
        c.point[0] - c.probe_centre[0],
        c.point[1] - c.probe_centre[1],
    ];
    let dist = n[0].hypot(n[1]);
    assert!(
        (dist - reach).abs() < 1e-9,
        "contact {dist} m from the probe centre"
    );
    let theta = eq.shape.theta_at(c.s_c, rod.cell_length());
    let along = (n[0] * theta.cos() + n[1] * theta.sin()) / dist;
    let cap = (c.surface - rod.length()).max(0.0) / rod.radius();
    // On the side the normal is perpendicular to the tangent; on the tip it leans back by α
    // (to within the node-to-node interpolation of the tangent angle in `theta_at`).
    assert!(
        (along + cap.sin()).abs() < 1e-5,
        "normal·tangent {along} on the {} (α {cap})",
        if cap > 0.0 { "tip" } else { "side" }
    );
    assert!(c.s_c <= rod.length() && c.surface >= c.s_c);
    assert!(
        c.friction.abs() <= mu * (1.0 + 1e-9),
        "friction {}",
        c.friction
    );
    Some((c.surface, c.friction))
}

/// Rig seed 1, cv8 of the probe family stopped the study: at the reversal of the approach the
/// probe friction, taken from the previous step's rolling direction, flipped sign every step
/// (+0.3, −0.3, ...) and the contact solve diverged. Coulomb friction solved with the
/// equilibrium sticks there instead: the whole protocol runs, and over a pull and return
/// through the same contact every step is in equilibrium, slides the way its friction
/// opposes or sticks inside the cone, and the reversal sticks.
#[test]
fn probe_family_contact_sticks_at_the_reversal_and_stays_in_equilibrium() {
    let params = probe_family();
    let mu = params.probe.friction;
    let mut rig = Rig::new(params.clone(), 1).unwrap();
    let frames = rig_sim::run_test(&mut rig, "cv8".parse().unwrap(), Default::default())
        .expect("probe family, rig seed 1, cv8 simulates");
    assert!(frames.iter().filter(|f| f.truth.in_contact).count() > 100);

    let mut rig = Rig::new(params, 1).unwrap();
    rig.set_test(Some("cv8".parse().unwrap())).unwrap();
    rig.start_run(1).unwrap();
    let (mut travel, mut peak, mut sticks, mut slides) = (0.0, 0.0_f64, 0, 0);
    let mut last: Option<(f64, f64)> = None;
    let mut step = |rig: &mut Rig, travel: f64, sticks: &mut usize, slides: &mut usize| {
        rig.step(0.05, travel).unwrap();
        let now = check_contact_equilibrium(rig, mu, 1e-4);
        if let (Some((s0, _)), Some((s1, f))) = (last, now) {
            if f.abs() < mu * (1.0 - 1e-9) {
                assert_eq!(s1, s0, "a contact inside the cone sticks");
                *sticks += 1;
            } else {
                // Friction +μ (cv: sign +1) goes with a growing surface coordinate.
                assert!((s1 - s0) * f >= -1e-12, "slides against its friction");
                *slides += 1;
            }
        }
        last = now;
        rig.truth().axial_force_n
    };
    while peak < 0.1 {
        travel += 0.04;
        peak = peak.max(step(&mut rig, travel, &mut sticks, &mut slides));
    }
    for _ in 0..60 {
        travel -= 0.01;
        step(&mut rig, travel, &mut sticks, &mut slides);
    }
    assert!(slides > 20, "{slides} sliding steps");
    assert!(sticks >= 1, "the reversal never stuck");
}

/// A soft rod with the probe 10 mm from its tip (the study's `soft-rod` family, cv8): the
/// contact rolls onto the rounded tip and the run reaches the stop force there; in the third
/// repetition it rolls over the tip's pole, and the error says which run and why.
#[test]
fn contact_rolls_onto_the_rounded_tip_and_sliding_off_it_is_a_typed_error() {
    let mut params = RigParams::default();
    params.rod.ei_eff_nm2 = 6.0e-4;
    params.rod.notch_ratio = 0.15;
    let mut rig = Rig::new(params.clone(), 1).unwrap();
    let frames = rig_sim::run_repetition(&mut rig, "cv8".parse().unwrap(), 1, Default::default())
        .expect("repetition 1 reaches the stop force");
    assert!(frames.iter().any(|f| f.truth.in_contact));

    rig.set_test(Some("cv8".parse().unwrap())).unwrap();
    rig.start_run(1).unwrap();
    let (mut travel, mut on_tip) = (0.0, 0);
    while rig.truth().axial_force_n < 0.1 {
        travel += 0.04;
        rig.step(0.05, travel).unwrap();
        // Pressed on its tip the soft rod takes an S shape; the cell where θ changes sign
        // carries the kink of the tendon's capstan law, which the check sees at 2e-4.
        if let Some((surface, _)) = check_contact_equilibrium(&rig, 0.0, 1e-3) {
            on_tip += usize::from(surface > rig.rod().length());
        }
    }
    assert!(on_tip > 0, "the contact never reached the tip");

    let mut rig = Rig::new(params, 1).unwrap();
    match rig_sim::run_test(&mut rig, "cv8".parse().unwrap(), Default::default()) {
        Err(SimError::InRun {
            test_id,
            repetition,
            source,
        }) => {
            assert_eq!((test_id.as_str(), repetition), ("cv8", 3));
            assert!(
                matches!(*source, SimError::ContactOffRod { .. }),
                "{source}"
            );
        }
        other => panic!("expected the contact to slide off the tip, got {other:?}"),
    }
}
