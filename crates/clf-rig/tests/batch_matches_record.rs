//! Training data from the deployed path: the virtual rig's batch mode (`rig_sim::run_test`,
//! what `python -m clf_rig dataset --simulate` calls) and `clf-rig record` on the in-process
//! virtual rig followed by the dataset builder (`recording::build_dataset`, what `dataset
//! --recordings` calls) give the same data for the same rig and seed: the same label
//! statistics (contact fraction, force distribution, location per test id) and the same strain
//! at matched motor positions, within the tolerances below.
//!
//! Both run `clf_rig::rig::rig_params` of one configuration: the same `experiment::Runner`
//! parameters, the same gauge model, the same servo profile. What differs is time: real time
//! with its scheduling against simulated time, and the noise streams drawn along it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use clf_rig::commands::record::{RecordOptions, record};
use clf_rig::config::Config;
use recording::{DatasetOptions, TruthLocation, build_dataset};
use rig_sim::{BatchOptions, Rig, TestId, run_test};

const TESTS: [&str; 2] = ["cv5", "cc3"];

/// The default protocol and safety limits with one repetition, a shorter settle and a faster
/// approach (1 mm/s, to keep the real-time run short); the paper's stop force and contact
/// threshold. Both paths take every value from it (`clf_rig::rig::rig_params`).
fn config() -> Config {
    Config::parse(
        r#"
[rig]
kind = "virtual"
[motor]
# A 1 Mbaud servo link (polled at 100 Hz) and a longer Bus Watchdog: a loaded test machine
# must not starve the real-time servo's replies or its watchdog.
baud = 1000000
bus_watchdog_ms = 1000
[protocol]
approach_speed_mm_s = 1.0
repetitions = 1
settle_s = 1.0
[safety]
hard_force_limit_n = 0.30
travel_min_mm = -1.0
travel_max_mm = 16.0
# Generous silence limits: a loaded test machine must not trip them by itself.
gauge_silence_ms = 1000
strain_silence_ms = 1500
return_after_abort = true
[virtual_rig]
seed = 11
strain_rate_hz = 100.0
"#,
    )
    .unwrap()
}

/// One data set's columns, as the comparison needs them.
struct Data {
    test_id: Vec<String>,
    motor_mm: Vec<f64>,
    force_n: Vec<f64>,
    contact: Vec<bool>,
    location_mm: Vec<f64>,
    strain: Vec<Vec<f32>>,
}

impl Data {
    fn of(&self, test: &str) -> Vec<usize> {
        (0..self.test_id.len())
            .filter(|&i| self.test_id[i] == test)
            .collect()
    }
}

fn recorded(dir: &Path) -> Data {
    let cfg = config();
    let mut virtual_rig = clf_rig::rig::virtual_rig_config(&cfg).unwrap();
    // Line timing to the timer's resolution: no spinning on a shared test machine.
    virtual_rig.gauge.precise_timing = false;
    let opts = RecordOptions {
        config: cfg,
        config_path: None,
        tests: TESTS.iter().map(|t| t.parse().unwrap()).collect(),
        out_dir: dir.to_path_buf(),
        odisi: None,
        motor: None,
        gauge: None,
        sim_control: None,
        sim_token: None,
        quiet: true,
        overwrite: true,
        infer: None,
        estimates: None,
        warm_up: None,
        ros2: Default::default(),
        on_event: None,
        virtual_rig: Some(virtual_rig),
        override_startup_checks: false,
        home_ticks: None,
        live: None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let reports = rt.block_on(record(opts)).unwrap();
    assert!(reports.iter().all(|r| r.completed), "{reports:?}");
    let paths: Vec<_> = reports.iter().map(|r| r.path.clone()).collect();
    let d = build_dataset(&paths, DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    let g = d.gauge_count;
    Data {
        test_id: d.test_id.clone(),
        motor_mm: d.motor_mm.clone(),
        force_n: d.force_n.clone(),
        contact: d.contact.clone(),
        location_mm: d.location_mm.clone(),
        strain: d.strain.chunks(g).map(<[f32]>::to_vec).collect(),
    }
}

fn simulated() -> Data {
    let cfg = config();
    let mut rig = Rig::new(clf_rig::rig::rig_params(&cfg), cfg.virtual_rig.seed).unwrap();
    let mut frames = Vec::new();
    for t in TESTS {
        let id: TestId = t.parse().unwrap();
        frames.extend(run_test(&mut rig, id, BatchOptions::default()).unwrap());
    }
    // The labels `dataset --simulate` makes of them (py/python/clf_rig/sources.py).
    Data {
        test_id: frames.iter().map(|f| f.test_id.to_string()).collect(),
        motor_mm: frames.iter().map(|f| f.motor_mm).collect(),
        force_n: frames.iter().map(|f| f.gauge_force_n).collect(),
        contact: frames.iter().map(|f| f.contact).collect(),
        location_mm: frames
            .iter()
            .map(|f| {
                if !f.contact {
                    f64::NAN
                } else if f.truth.in_contact {
                    f.truth.s_c_mm
                } else {
                    f.truth.design_s_mm
                }
            })
            .collect(),
        strain: frames.into_iter().map(|f| f.strain_ue).collect(),
    }
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Index of the frame of `idx` on the approach (before the furthest motor position) whose
/// motor position is nearest `mm`.
fn on_approach(d: &Data, idx: &[usize], mm: f64) -> usize {
    let peak = idx
        .iter()
        .copied()
        .max_by(|&a, &b| d.motor_mm[a].total_cmp(&d.motor_mm[b]))
        .unwrap();
    idx.iter()
        .copied()
        .filter(|&i| i <= peak)
        .min_by(|&a, &b| {
            (d.motor_mm[a] - mm)
                .abs()
                .total_cmp(&(d.motor_mm[b] - mm).abs())
        })
        .unwrap()
}

#[test]
fn batch_data_match_recorded_data_of_the_same_rig() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recorded(dir.path());
    let sim = simulated();
    for test in TESTS {
        let (ri, si) = (rec.of(test), sim.of(test));
        assert!(
            ri.len() > 100 && si.len() > 100,
            "{test}: {} / {}",
            ri.len(),
            si.len()
        );
        // Contact fraction: the share of frames whose gauge reading is at the threshold.
        let frac = |d: &Data, idx: &[usize]| {
            idx.iter().filter(|&&i| d.contact[i]).count() as f64 / idx.len() as f64
        };
        let (fr, fs) = (frac(&rec, &ri), frac(&sim, &si));
        // Force distribution over the contact frames.
        let forces = |d: &Data, idx: &[usize]| -> Vec<f64> {
            idx.iter()
                .filter(|&&i| d.contact[i])
                .map(|&i| d.force_n[i])
                .collect()
        };
        let (mut rf, mut sf) = (forces(&rec, &ri), forces(&sim, &si));
        let (rm, sm) = (mean(&rf), mean(&sf));
        let (r90, s90) = (quantile(&mut rf, 0.9), quantile(&mut sf, 0.9));
        let (rmax, smax) = (quantile(&mut rf, 1.0), quantile(&mut sf, 1.0));
        // Location of the contact frames that have one.
        let locs = |d: &Data, idx: &[usize]| -> Vec<f64> {
            idx.iter()
                .map(|&i| d.location_mm[i])
                .filter(|l| l.is_finite())
                .collect()
        };
        let (rl, sl) = (mean(&locs(&rec, &ri)), mean(&locs(&sim, &si)));
        eprintln!(
            "{test}: frames {} / {}; contact fraction {fr:.3} / {fs:.3}; force on contact N mean {rm:.4} / {sm:.4}, p90 {r90:.4} / {s90:.4}, max {rmax:.4} / {smax:.4}; location mm {rl:.2} / {sl:.2} (recorded / batch)",
            ri.len(),
            si.len()
        );
        // One repetition holds 70-95 contact samples; where the force ramps slowly through the
        // 0.01 N threshold the gauge's 3 mN noise decides a few dozen of them, and the real-time
        // run's timing differs from run to run: 0.10 covers that, a model that differs does not.
        assert!(
            (fr - fs).abs() <= 0.10,
            "{test}: contact fraction {fr} vs {fs}"
        );
        assert!(
            (rm - sm).abs() <= 0.01,
            "{test}: mean contact force {rm} vs {sm}"
        );
        assert!(
            (r90 - s90).abs() <= 0.015,
            "{test}: p90 force {r90} vs {s90}"
        );
        // The 20 Hz samples reach near the 0.10 N stop (the reading that stops falls between
        // samples), not far past it.
        for m in [rmax, smax] {
            assert!(
                (0.08..0.14).contains(&m),
                "{test}: largest sampled force {m}"
            );
        }
        assert!((rl - sl).abs() <= 1.0, "{test}: location {rl} vs {sl}");
        // Strain at matched motor positions on the approach: free bending and in contact.
        let furthest = |d: &Data, idx: &[usize]| {
            idx.iter()
                .map(|&i| d.motor_mm[i])
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let (rr, sr) = (furthest(&rec, &ri), furthest(&sim, &si));
        // The stop comes at the same travel (the same placement of the probe for the seed),
        // give or take what a loaded machine adds to the real-time stop (0.3 mm is 0.3 s of
        // the 1 mm/s approach).
        assert!(
            (rr - sr).abs() <= 0.3,
            "{test}: furthest travel {rr} vs {sr} mm"
        );
        let reach = rr.min(sr);
        for share in [0.3, 0.6, 0.9, 0.99] {
            let mm = share * reach;
            let (a, b) = (on_approach(&rec, &ri, mm), on_approach(&sim, &si, mm));
            let (sa, sb) = (&rec.strain[a], &sim.strain[b]);
            let mut diff: Vec<f64> = sa
                .iter()
                .zip(sb)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(x, y)| f64::from(x - y).abs())
                .collect();
            let mut size: Vec<f64> = sa
                .iter()
                .filter(|x| x.is_finite())
                .map(|x| f64::from(*x).abs())
                .collect();
            let (d50, s50) = (quantile(&mut diff, 0.5), quantile(&mut size, 0.5));
            eprintln!(
                "{test} at {mm:.3} mm (recorded {:.3}, batch {:.3}): median |strain| {s50:.1} µε, median |difference| {d50:.1} µε",
                rec.motor_mm[a], sim.motor_mm[b]
            );
            assert!(
                d50 <= 15.0 + 0.1 * s50,
                "{test} at {mm:.3} mm: strain differs by {d50:.1} µε (median |strain| {s50:.1})"
            );
        }
    }
}
