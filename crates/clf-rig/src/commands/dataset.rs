//! `clf-rig dataset RECORDINGS... --out F.{csv,parquet} [--rate 20] [--labels truth|mocap]`:
//! a thin wrapper over [`recording::build_dataset`] and its CSV / Parquet export.
//!
//! Contact locations come from the virtual rig's `/sim/truth` (`--labels truth`) or from the
//! motion-capture markers (`--labels mocap`, [`recording::MocapLocation`] with the default rig
//! geometry and probe calibration, which are the virtual rig's); a frame the labeller refuses or
//! flags invalid gives no location.

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use recording::{DatasetOptions, LocationSource, MocapLocation, TruthLocation};

use crate::cli::{DatasetArgs, LabelSource};
use crate::exit;

enum Format {
    Csv,
    Parquet,
}

fn format_of(path: &Path) -> anyhow::Result<Format> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("csv") => Ok(Format::Csv),
        Some(e) if e.eq_ignore_ascii_case("parquet") => Ok(Format::Parquet),
        _ => Err(exit::usage(anyhow::anyhow!(
            "--out {}: the file name must end in .csv or .parquet",
            path.display()
        ))),
    }
}

pub fn run(args: DatasetArgs) -> anyhow::Result<ExitCode> {
    let format = format_of(&args.out)?;
    if !(args.rate.is_finite() && args.rate > 0.0) {
        return Err(exit::usage(anyhow::anyhow!(
            "--rate must be a positive number of Hz, got {}",
            args.rate
        )));
    }
    let options = DatasetOptions {
        rate_hz: args.rate,
        contact_threshold_n: args.contact_threshold,
        ..DatasetOptions::default()
    };
    let location: Box<dyn LocationSource> = match args.labels {
        LabelSource::Truth => Box::new(TruthLocation),
        LabelSource::Mocap => Box::new(MocapLocation::default()),
    };
    let partial = recording::build_dataset(&args.recordings, options, location)
        .context("building the dataset")?;
    let ds = partial.value;
    for r in &ds.reports {
        tracing::info!(
            "{}: {} samples from {} strain frames ({} contact, {} without location)",
            r.path.display(),
            r.samples,
            r.strain_frames,
            r.contact_samples,
            r.contact_without_location
        );
    }
    if let Some(damage) = &partial.damage {
        tracing::error!("stopped at a damaged recording: {damage}");
    }
    match format {
        Format::Csv => recording::write_csv(&ds, &args.out, None),
        Format::Parquet => recording::write_parquet(&ds, &args.out, None),
    }
    .with_context(|| format!("writing {}", args.out.display()))?;
    let summary = serde_json::json!({
        "output": args.out,
        "samples": ds.len(),
        "recordings": ds.sources.len(),
        "rate_hz": ds.rate_hz,
        "gauges": ds.gauge_count,
        "damage": partial.damage.as_ref().map(ToString::to_string),
    });
    writeln!(std::io::stdout(), "{summary}")?;
    Ok(exit::code(if partial.damage.is_some() {
        exit::ERROR
    } else {
        exit::OK
    }))
}
