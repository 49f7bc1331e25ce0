//! Builds a 20 Hz dataset from recordings (contact location from `/sim/truth`) and writes it as
//! CSV and Parquet with Gaussian force targets (64 regions, sigma 2.65 mm): the library calls
//! behind `clf-rig dataset`.
//!
//! `cargo run -p recording --example export_dataset -- OUT_PREFIX IN.mcap [IN.mcap ...]`
//! writes `OUT_PREFIX.csv` and `OUT_PREFIX.parquet`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use recording::*;

fn main() {
    let mut args = std::env::args().skip(1);
    let prefix = args
        .next()
        .expect("usage: export_dataset OUT_PREFIX IN.mcap...");
    let inputs: Vec<String> = args.collect();
    let ds = build_dataset(&inputs, DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    let regions = clf_infer::Regions::default();
    let tau = clf_infer::targets::dataset_targets(
        &regions,
        2.65,
        &ds.contact,
        &ds.force_n,
        &ds.location_mm,
    )
    .unwrap();
    let targets = Some(TargetColumns {
        regions: regions.count,
        values: &tau,
    });
    write_csv(&ds, format!("{prefix}.csv"), targets).unwrap();
    write_parquet(&ds, format!("{prefix}.parquet"), targets).unwrap();
}
